"""ARCHITECTURE.md cannot go stale silently: its names exist, its layers are the tested ones, its example runs.

* Every dotted name ``edlfunnel.x.y`` it cites is imported (the longest importable module,
  then attributes), and every repository path (``src/edlfunnel/...``, ``tests/...``,
  ``benchmarks/...``, ``examples/...``) exists.
* Every other name in backticks (``StepModelCache``, ``on_failure="flag"``,
  ``random_start(options.seed)``) is an identifier somewhere in the package, the
  benchmarks or the tests, so that a rename shows up here.
* The layer line names the layers of ``tests/test_imports.py`` (``LAYERS``), in order, and
  every module it places sits in that layer there.
* The worked example ``examples/new_scenario.py`` runs in a fresh interpreter, prints that
  its funnel is certified, verified and not falsified, and has at most
  :data:`MAX_EXAMPLE_LINES` lines, the count ARCHITECTURE.md states.
"""

import ast
import importlib
import keyword
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "ARCHITECTURE.md"
EXAMPLE = ROOT / "examples" / "new_scenario.py"

#: The worked example's promise: a new scenario in under 50 lines, comments included.
MAX_EXAMPLE_LINES = 50

#: Generous bound on the example's wall time (s); it takes about 2 s on two cores.
EXAMPLE_SECONDS = 60

DOTTED = re.compile(r"\bedlfunnel(?:\.[A-Za-z_]\w*)+")
PATH = re.compile(r"(?<![\w/])(?:src/edlfunnel|tests|benchmarks|examples|notebooks|book|scripts)/[\w/.<>-]*")
BACKTICKED = re.compile(r"`([^`]+)`", re.S)
IDENTIFIER = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")


def map_text():
    return MAP.read_text(encoding="utf-8")


def resolve(dotted):
    """The object a dotted name ``edlfunnel.x.y`` names: its longest importable module, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            value = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            value = getattr(value, attribute)  # AttributeError names what is missing
        return value
    raise ModuleNotFoundError(dotted)


def source_identifiers():
    """Every identifier of the package, the benchmarks and the tests: names, attributes, definitions, arguments."""
    names = set()
    for folder in ("src/edlfunnel", "benchmarks", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Name):
                    names.add(node.id)
                elif isinstance(node, ast.Attribute):
                    names.add(node.attr)
                elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    names.add(node.name)
                elif isinstance(node, ast.arg):
                    names.add(node.arg)
                elif isinstance(node, ast.keyword) and node.arg:
                    names.add(node.arg)
                elif isinstance(node, ast.alias):
                    names.update((node.asname or node.name).split("."))
    return names


def cited_identifiers(text):
    """Names in backticks that are not dotted ``edlfunnel`` names: ``x``, ``x.y``, ``x=…``, ``x(…)``."""
    cited = set()
    for span in BACKTICKED.findall(text):
        span = " ".join(span.split())
        if DOTTED.search(span) or PATH.search(span):
            continue
        match = IDENTIFIER.match(span)
        if match is None:
            continue
        rest = span[match.end():]
        if (rest == "" or rest[0] in "=(") and not keyword.iskeyword(match.group()):
            cited.update(match.group().split("."))
    return cited


def test_every_dotted_name_resolves():
    names = sorted(set(DOTTED.findall(map_text())))
    assert len(names) > 50  # the map cites the package by dotted names, so the check has work to do
    missing = []
    for name in names:
        try:
            resolve(name)
        except (ImportError, AttributeError) as error:
            missing.append(f"{name}: {error}")
    assert not missing, "ARCHITECTURE.md cites names that do not exist:\n" + "\n".join(missing)


def test_every_path_exists():
    paths = sorted({p.rstrip(".") for p in PATH.findall(map_text()) if "<" not in p})
    assert "src/edlfunnel/funnel/methods.py" in paths
    missing = [p for p in paths if not (ROOT / p).exists()]
    assert not missing, f"ARCHITECTURE.md cites paths that do not exist: {missing}"


def test_every_backticked_name_is_an_identifier_of_the_code():
    cited = cited_identifiers(map_text())
    assert {"_CERTIFICATE_OPTIONS", "BENCH_METHODS", "on_failure"} <= cited
    unknown = sorted(cited - source_identifiers())
    assert not unknown, f"ARCHITECTURE.md cites names found nowhere in src/, benchmarks/ or tests/: {unknown}"


def test_the_checks_catch_a_stale_name():
    with pytest.raises(AttributeError):
        resolve("edlfunnel.funnel.stage.NoSuchCache")
    assert cited_identifiers("`no_such_option=3` and `x̄ᵀ P x̄`") == {"no_such_option"}
    assert "no_such_option" not in source_identifiers()


def test_the_layer_line_is_the_tested_one():
    tree = ast.parse((ROOT / "tests" / "test_imports.py").read_text(encoding="utf-8"))
    layers = next(ast.literal_eval(node.value) for node in tree.body
                  if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "LAYERS" for t in node.targets))
    line = next(paragraph for paragraph in map_text().split("\n\n") if paragraph.startswith("**base** →"))
    parts = [part.strip() for part in line.split("→")]
    assert [re.match(r"\*\*(.+?)\*\*", part).group(1) for part in parts] == [name for name, _ in layers]
    for part, (name, prefixes) in zip(parts, layers):
        for module in DOTTED.findall(part):
            assert any(module == p or module.startswith(p + ".") for p in prefixes), (module, name)


def test_the_example_runs_and_certifies():
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")])))
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(EXAMPLE)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=10 * EXAMPLE_SECONDS)
    seconds = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert any(line.startswith("certified: True (exact step)") for line in lines), done.stdout
    assert "verify success: True" in lines, done.stdout
    assert any(line.endswith("(no violation found: True)") for line in lines), done.stdout
    assert seconds < EXAMPLE_SECONDS, f"the example took {seconds:.1f} s"


def test_the_example_is_short_and_the_map_says_how_short():
    count = len(EXAMPLE.read_text(encoding="utf-8").splitlines())
    assert count <= MAX_EXAMPLE_LINES
    stated = {int(n) for n in re.findall(r"in (\d+) lines", map_text())}
    assert stated == {count}, f"ARCHITECTURE.md says {sorted(stated)} lines, the example has {count}"


def test_the_readme_points_to_the_map():
    assert "ARCHITECTURE.md" in (ROOT / "README.md").read_text(encoding="utf-8")
