"""The package's layers, its import graph, and what ``import edlfunnel`` costs.

The modules of :mod:`edlfunnel` sit in layers (:data:`LAYERS`, low to high), and two rules
hold for the imports between them:

* no module imports a module of a higher layer. This counts every ``import`` statement,
  those inside functions too: a lazy import defers the cost, not the dependency;
* no modules import each other round a circle when they are loaded. This counts the
  imports that run on import (outside any function): those are the ones whose order can
  leave a module half-initialised.

Together they leave one kind of circle: a lazy back-reference inside one layer (a
function of ``funnel.claims`` reads the certificate types of ``funnel.result``, which
imports ``claims`` when it loads). A circle through two layers needs an upward import,
which the first rule refuses, lazy or not. The one exemption is the lazy re-export table
of ``edlfunnel/__init__.py``, which loads names with :func:`importlib.import_module` on
first access and so has no import statement to count.

The graph is read from the source with :mod:`ast` (relative imports resolved), so the
rules are checked without importing anything; a small fake package in ``tmp_path`` shows
that the checker reports a circle and an upward import when there is one, and not a lazy
back-reference.
"""

import ast
import io
import os
import re
import subprocess
import sys
import textwrap
import tokenize
from pathlib import Path

import pytest

import edlfunnel

SOURCE = Path(edlfunnel.__file__).parent

#: The layers of the package, low to high: (name, module prefixes). A module belongs to
#: the layer of its longest matching prefix and may import only its own layer and lower ones.
#:
#: * base: arrays and checks, polynomials, ellipsoids, Taylor models, systems (sympy),
#:   trajectories, LQR, the BLAS-thread helper and the models (built on :class:`System`).
#: * sampled: the sampled-SOS certificates, their SDPs and interior-point methods.
#: * solvers: the funnel package, and the trajectory optimiser beside it (it needs only the
#:   base; it sits here so that nothing below a solver reaches for it).
#: * special cases: :mod:`~edlfunnel.sos` and :mod:`~edlfunnel.roa`. The region of
#:   attraction is the time-invariant special case of a funnel and sits above the funnel
#:   package: it raises the funnel's :class:`~edlfunnel.funnel.CertificateError` and checks
#:   its solver with :func:`~edlfunnel.funnel.options.check_sdp_solver`, so that one
#:   exception and one solver check serve both. :mod:`~edlfunnel.sos` needs only the
#:   sampled layer.
#: * scenarios: ready-made problems (funnel problems, optimised references).
#: * applications: figures, sweeps and benchmarks, which may use everything.
LAYERS = (
    ("base", ("edlfunnel._checks", "edlfunnel._threads", "edlfunnel.progress", "edlfunnel.polynomials",
              "edlfunnel.ellipsoids", "edlfunnel.taylor_models", "edlfunnel.systems", "edlfunnel.trajectory",
              "edlfunnel.lqr", "edlfunnel.models")),
    ("sampled", ("edlfunnel.sampled",)),
    ("solvers", ("edlfunnel.funnel", "edlfunnel.trajopt")),
    ("special cases", ("edlfunnel.sos", "edlfunnel.roa")),
    ("scenarios", ("edlfunnel.scenarios",)),
    ("applications", ("edlfunnel.plotting", "edlfunnel.entry_plotting", "edlfunnel.sweep")),
)

#: What ``import edlfunnel`` may take, best of three fresh interpreters (the project's goal).
IMPORT_SECONDS = 1.5


# ---------------------------------------------------------------------------- the checker

def module_files(root, package):
    """Map each module name of a package to its source file.

    Parameters
    ----------
    root : Path
        The package's directory (the one holding its ``__init__.py``).
    package : str
        The package's import name.

    Returns
    -------
    dict of str to Path
        ``"pkg.sub.mod"`` for ``pkg/sub/mod.py``, ``"pkg.sub"`` for ``pkg/sub/__init__.py``.
    """
    files = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join((package,) + parts)] = path
    return files


def import_graph(root, package):
    """Every import of a package's modules by another of its modules, lazy ones included.

    Parameters
    ----------
    root : Path
        The package's directory.
    package : str
        The package's import name.

    Returns
    -------
    dict of str to dict of str to (int, bool)
        For each module, the modules of the package it imports, each with the line of its
        first import statement and whether every one of them is lazy (inside a function,
        so run on call rather than on import). ``from .x import name`` counts as an import
        of ``x.name`` when that is a module, else of ``x``; ``import x.y`` as one of ``x.y``.
    """
    files = module_files(root, package)
    graph = {}
    for module, path in files.items():
        here = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets = {}
        for node, lazy in _imports(ast.parse(path.read_text(), filename=str(path)), lazy=False):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = here.split(".")
                    anchor = anchor[:len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in files else base
                         for alias in node.names]
            for name in names:
                while name and name not in files:
                    name = name.rpartition(".")[0]
                if not name or name == module:
                    continue
                # The first import that runs on import, else the first lazy one.
                if name not in targets or targets[name][1] and not lazy:
                    targets[name] = (node.lineno, lazy)
        graph[module] = targets
    return graph


def _imports(node, lazy):
    """(import statement, inside a function) for every import under ``node``, in source order."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            yield child, lazy
        yield from _imports(child, lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))


def import_cycles(graph):
    """The circles of a graph: its strongly connected components of more than one module.

    Parameters
    ----------
    graph : dict of str to iterable of str
        Each module's imports.

    Returns
    -------
    list of list of str
        Each circle's modules, sorted; the circles sorted by their first module.
    """
    # Tarjan's algorithm, iterative so that a deep package cannot reach the recursion limit.
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return sorted(cycles)


def loaded_on_import(graph):
    """Each module's imports that run when it is loaded (:func:`import_graph`'s, less the lazy ones)."""
    return {module: {target for target, (_, lazy) in targets.items() if not lazy} for module, targets in graph.items()}


def layer_of(module, layers):
    """The index in ``layers`` of a module's layer (its longest matching prefix), or None."""
    best, level = -1, None
    for i, (_, prefixes) in enumerate(layers):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, level = len(prefix), i
    return level


def upward_imports(graph, layers, root_package):
    """Every import of a module from a higher layer than the importer's.

    Parameters
    ----------
    graph : dict of str to dict of str to int
        :func:`import_graph`'s result.
    layers : sequence of (str, sequence of str)
        Layer names and module prefixes, low to high (:data:`LAYERS`).
    root_package : str
        The package whose ``__init__`` is exempt (its lazy re-export table).

    Returns
    -------
    list of str
        ``"importer (layer) -> imported (layer), line n"``, sorted.
    """
    arrows = []
    for module, targets in graph.items():
        if module == root_package:
            continue
        for target, (line, _) in targets.items():
            if target == root_package:
                arrows.append(f"{module} -> {target} (the package root), line {line}")
                continue
            low, high = layer_of(module, layers), layer_of(target, layers)
            if high > low:
                arrows.append(f"{module} ({layers[low][0]}) -> {target} ({layers[high][0]}), line {line}")
    return sorted(arrows)


# ---------------------------------------------------------------------------- the rules

GRAPH = import_graph(SOURCE, "edlfunnel")


def test_every_module_has_a_layer():
    unplaced = [module for module in GRAPH if module != "edlfunnel" and layer_of(module, LAYERS) is None]
    assert not unplaced, f"modules missing from LAYERS: {unplaced}"


def test_every_layer_entry_names_a_module():
    stale = [prefix for _, prefixes in LAYERS for prefix in prefixes if prefix not in GRAPH]
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_no_import_cycles():
    cycles = import_cycles(loaded_on_import(GRAPH))
    assert not cycles, "import cycles (imports that run on import):\n" + "\n".join(map(str, cycles))


def test_no_upward_imports():
    arrows = upward_imports(GRAPH, LAYERS, "edlfunnel")
    assert not arrows, "imports from a higher layer:\n" + "\n".join(arrows)


def test_checker_reports_a_cycle_and_an_upward_import(tmp_path):
    # A fake package: low <-> other (a circle on import), low -> high (upward, lazy), user ->
    # low and sub.deep (downward), sub.deep -> low with a lazy low -> sub.deep (a lazy
    # back-reference, no circle), and `import fake.sub.deep` resolved to its module.
    files = {
        "__init__.py": "",
        "low.py": ("from . import other\n\ndef f():\n    from .high import g\n    return g\n\n"
                   "def k():\n    from .sub import deep\n    return deep\n"),
        "other.py": "from fake.low import f\n",
        "high.py": "def g():\n    return 1\n",
        "user.py": "import fake.sub.deep\nfrom .low import f\n",
        "sub/__init__.py": "",
        "sub/deep.py": "from ..low import f\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    graph = import_graph(tmp_path, "fake")
    assert graph["fake.low"] == {"fake.other": (1, False), "fake.high": (4, True), "fake.sub.deep": (8, True)}
    assert graph["fake.user"] == {"fake.sub.deep": (1, False), "fake.low": (2, False)}
    layers = (("bottom", ("fake.low", "fake.other", "fake.sub")), ("top", ("fake.high", "fake.user")))
    assert import_cycles(loaded_on_import(graph)) == [["fake.low", "fake.other"]]
    assert upward_imports(graph, layers, "fake") == ["fake.low (bottom) -> fake.high (top), line 4"]


def test_the_real_graph_is_read():
    # The rules above are not vacuous: the checker sees the package's imports, lazy ones too.
    assert GRAPH["edlfunnel.funnel.result"]["edlfunnel.funnel.claims"][1] is False
    assert GRAPH["edlfunnel.plotting"]["edlfunnel.roa"][1] is True
    assert GRAPH["edlfunnel.sampled.ipm"]["edlfunnel._threads"][1] is False
    assert sum(map(len, GRAPH.values())) > 100


# ---------------------------------------------------------------------------- the lazy root

def fresh_python(code):
    """Run ``code`` in a new interpreter (this one's environment, matplotlib's Agg backend) and return its stdout."""
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_import_time():
    code = """
        import time
        start = time.perf_counter()
        import edlfunnel
        print(time.perf_counter() - start)
    """
    times = [float(fresh_python(code)) for _ in range(3)]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    assert min(times) < IMPORT_SECONDS, (f"import edlfunnel took {', '.join(f'{t:.2f}' for t in times)} s "
                                         f"(goal {IMPORT_SECONDS} s; load average {load:.1f})")


def test_import_loads_no_heavy_package():
    loaded = fresh_python("""
        import sys
        import edlfunnel
        print(" ".join(name for name in ("matplotlib", "pandas", "sympy", "scipy", "cvxpy") if name in sys.modules))
    """)
    assert loaded.split() == []


def test_star_import_leaves_matplotlib_out():
    loaded = fresh_python("""
        import sys
        from edlfunnel import *
        print(sorted(name for name in ("matplotlib", "edlfunnel.plotting") if name in sys.modules))
        print(Funnel.__name__, sampling_sos.__name__, funnel.__name__)
    """)
    assert loaded.splitlines() == ["[]", "Funnel sampling_sos edlfunnel.funnel"]


def public_submodules():
    """The package's public submodules, from the source tree (not from the package's own listing)."""
    return sorted(module.rpartition(".")[2] for module in GRAPH
                  if module.count(".") == 1 and not module.rpartition(".")[2].startswith("_"))


def test_every_public_name_resolves():
    # Call the module __getattr__ itself: in this process, earlier imports have already
    # made many of these plain attributes.
    for name in edlfunnel.__all__:
        assert edlfunnel.__getattr__(name) is getattr(edlfunnel, name), name
    assert edlfunnel.Funnel is edlfunnel.funnel.Funnel
    assert edlfunnel.sos_gram is edlfunnel.sos.sos_gram
    assert edlfunnel.solve_trajopt is edlfunnel.trajopt.solve_trajopt
    assert edlfunnel.verify is edlfunnel.funnel.verify


@pytest.mark.parametrize("name", public_submodules())
def test_every_submodule_is_an_attribute(name):
    import importlib

    assert edlfunnel.__getattr__(name) is importlib.import_module(f"edlfunnel.{name}")


def test_lazy_names_in_a_fresh_interpreter():
    # ef.sweep raised AttributeError when nothing had imported edlfunnel.sweep yet.
    listed, sweep, plotting = fresh_python("""
        import edlfunnel
        print(" ".join(dir(edlfunnel)))
        print(edlfunnel.sweep.__name__, edlfunnel.sweep.sweep.__name__)
        print(edlfunnel.plotting.plot_rho.__name__)
    """).splitlines()
    missing = [name for name in [*edlfunnel.__all__, *public_submodules()] if name not in listed.split()]
    assert not missing, f"dir(edlfunnel) does not list {missing}"
    assert "plotting" not in edlfunnel.__all__  # `import *` must not load matplotlib
    assert (sweep, plotting) == ("edlfunnel.sweep sweep", "plot_rho")


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'not_a_name'"):
        edlfunnel.not_a_name
    with pytest.raises(AttributeError, match="has no attribute '_private'"):
        edlfunnel._private


def test_every_identifier_has_one_spelling():
    # American for every name in the package, as the option value shapes="optimized" is
    # (optimized_funnel, normalized_steps); prose in comments and docstrings may stay British.
    british = re.compile(r"normalis|optimis|whitenis", re.IGNORECASE)
    found = []
    for path in sorted(SOURCE.rglob("*.py")):
        for token in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
            if token.type == tokenize.NAME and british.search(token.string):
                found.append(f"{path.relative_to(SOURCE)}:{token.start[0]} {token.string}")
    assert not found, f"British spellings in identifiers: {found}"
