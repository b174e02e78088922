"""Doctest collection of the benchmark suite: ``pydrake_reference.py`` needs drake, which is not installed here."""

collect_ignore = ["pydrake_reference.py"]
