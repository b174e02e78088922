"""``python -m benchmarks``: run the suite (:func:`benchmarks.cli.main`)."""

from .cli import main

main()
