"""Every public argument is documented, and every documented argument exists.

In the way of python-control's ``control/tests/docstrings_test.py``: for each public
callable reachable from a public module's ``__all__`` (functions, classes, and the
classes' public methods), every parameter of :func:`inspect.signature` (except
``self``/``cls``; ``*args``/``**kwargs`` by their starred names) must appear in the
numpydoc "Parameters" (or "Other Parameters") section of its docstring, and that section
must name nothing the signature does not have. A class is documented in its own docstring
or its ``__init__``'s; a dataclass may document its fields under "Attributes" instead.

The docstring is parsed here rather than with numpydoc, which the project does not
depend on; the parser reads only section headers and the entry lines under them.
"""

import ast
import dataclasses
import importlib
import inspect
import json
import pathlib
import re
import types

import pytest

#: Every public module, and every module a notebook imports or reaches by attribute
#: (:func:`notebook_modules` checks that none is missing), and the modules of the
#: benchmark suite beside the library.
MODULES = [
    "edlfunnel",
    "edlfunnel.funnel",
    "edlfunnel.scenarios",
    "edlfunnel.models",
    "edlfunnel.systems",
    "edlfunnel.ellipsoids",
    "edlfunnel.polynomials",
    "edlfunnel.lqr",
    "edlfunnel.trajectory",
    "edlfunnel.trajopt",
    "edlfunnel.roa",
    "edlfunnel.sos",
    "edlfunnel.taylor_models",
    "edlfunnel.plotting",
    "edlfunnel.entry_plotting",
    "edlfunnel.scenarios.msl_reference",
    "edlfunnel.scenarios.msl_analysis",
    "edlfunnel.sweep",
    "edlfunnel.progress",
    "edlfunnel.sampled",
    "edlfunnel.funnel.stage",
    "edlfunnel.funnel.disturbances",
    "edlfunnel.funnel.diagnostics",
    "benchmarks.common",
    "benchmarks.methods",
    "benchmarks.shapes",
    "benchmarks.threads",
    "benchmarks.per_knot",
    "benchmarks.monte_carlo",
    "benchmarks.scaling",
    "benchmarks.verify",
    "benchmarks.ipm",
    "benchmarks.waits",
    "benchmarks.targets",
    "benchmarks.cli",
]

#: Public classes whose constructor cannot be inspected (an ``__init__`` from outside the
#: package, not a dataclass), each with the reason it needs no Parameters section. Any
#: other such class fails the test by name. There are none.
UNINSPECTABLE = {}

#: Known documentation gaps (bugs in src/, found when the notebooks' modules were added):
#: public callable -> its undocumented parameters. Each is a strict xfail, so documenting
#: the parameters makes it pass and the entry must then be removed.
KNOWN_GAPS = {}

NOTEBOOKS = pathlib.Path(__file__).resolve().parents[1] / "notebooks"

#: Callables exempt from the check, each with its reason. Only deprecated aliases belong
#: here (an alias documents itself by pointing at the name it stands for); there are none.
EXEMPT = {}

#: Sections under which parameters are listed.
PARAMETER_SECTIONS = ("Parameters", "Other Parameters")

_HEADER = re.compile(r"^\s*-{3,}\s*$")
_ENTRY = re.compile(r"^(?P<names>\*{0,2}[A-Za-z_][\w]*(?:\s*,\s*\*{0,2}[A-Za-z_][\w]*)*)\s*(?::.*)?$")


def sections(docstring):
    """Map each numpydoc section title to the names its entry lines list."""
    lines = inspect.cleandoc(docstring or "").splitlines()
    found = {}
    title, indent = None, None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and _HEADER.match(lines[i + 1]) and line.strip():
            title, indent = line.strip(), len(line) - len(line.lstrip())
            found.setdefault(title, [])
            continue
        if title is None or not line.strip() or _HEADER.match(line):
            continue
        if len(line) - len(line.lstrip()) != indent:
            continue  # a description line, indented under its entry
        match = _ENTRY.match(line.strip())
        if match:
            found[title].extend(name.strip() for name in match["names"].split(","))
    return found


def parameter_names(signature):
    """Names a docstring must list for ``signature``: starred for *args and **kwargs."""
    names = []
    for parameter in signature.parameters.values():
        if parameter.name in ("self", "cls"):
            continue
        star = {inspect.Parameter.VAR_POSITIONAL: "*", inspect.Parameter.VAR_KEYWORD: "**"}
        names.append(star.get(parameter.kind, "") + parameter.name)
    return names


def documented(names):
    """Documented names with their stars dropped, for comparison in either spelling."""
    return {name.lstrip("*") for name in names}


def ours(obj):
    return getattr(obj, "__module__", "").startswith("edlfunnel")


def public_callables():
    """(qualified name, callable, kind) for every public function, class and method."""
    seen = {}
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.ismodule(obj) or not callable(obj) or not ours(obj):
                continue
            if inspect.isclass(obj):
                seen.setdefault(f"{obj.__module__}.{obj.__qualname__}", (obj, "class"))
                for klass in obj.__mro__:
                    if not ours(klass):
                        continue
                    for attr, member in vars(klass).items():
                        if attr.startswith("_"):
                            continue
                        if isinstance(member, (staticmethod, classmethod)):
                            member = member.__func__
                        if inspect.isfunction(member):
                            key = f"{obj.__module__}.{obj.__qualname__}.{attr}"
                            seen.setdefault(key, (member, "method"))
            else:
                seen.setdefault(f"{obj.__module__}.{getattr(obj, '__qualname__', name)}", (obj, "function"))
    return sorted((key, obj, kind) for key, (obj, kind) in seen.items())


def _modules_of_chain(root, names):
    """The modules met walking ``root.names[0].names[1]…`` by attribute (stops at the first non-module)."""
    found, obj, dotted = [], importlib.import_module(root), root
    for name in names:
        obj = getattr(obj, name, None)
        if not isinstance(obj, types.ModuleType):
            break
        dotted = f"{dotted}.{name}"
        found.append(dotted)
    return found


def _attribute_chain(node):
    """(base name, [attr, attr, …]) of an ``a.b.c`` expression, or None."""
    names = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    return (node.id, names[::-1]) if isinstance(node, ast.Name) else None


def code_modules(source):
    """Every edlfunnel module a piece of code imports, or reaches as ``alias.module.…`` of an imported one."""
    tree = ast.parse(source)
    aliases, found = {}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for item in node.names:
                if item.name.split(".")[0] == "edlfunnel":
                    found.add(item.name)
                    aliases[item.asname or item.name.split(".")[0]] = item.asname and item.name or "edlfunnel"
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "edlfunnel":
            found.add(node.module)
            for item in node.names:
                found.update(_modules_of_chain(node.module, [item.name]))
                if f"{node.module}.{item.name}" in found:
                    aliases[item.asname or item.name] = f"{node.module}.{item.name}"
    for node in ast.walk(tree):
        chain = _attribute_chain(node) if isinstance(node, ast.Attribute) else None
        if chain and chain[0] in aliases:
            found.update(_modules_of_chain(aliases[chain[0]], chain[1]))
    return found


def notebook_modules():
    """{module: [notebooks]} for every edlfunnel module the notebooks' code cells use."""
    used = {}
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        # One program per notebook: the imports cell names the aliases the later cells use.
        cells = json.loads(path.read_text())["cells"]
        for module in code_modules("\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")):
            used.setdefault(module, set()).add(path.name)
    return used


def class_contract(klass):
    """The signature, the listed parameters and the listed attributes of a class.

    ``None`` when the class's ``__init__`` comes from outside the package (an
    exception's, say) and it is not a dataclass.
    """
    init = next((c.__dict__["__init__"] for c in klass.__mro__ if "__init__" in c.__dict__), None)
    if init is None or not ours(init) and not dataclasses.is_dataclass(klass):
        return None
    found = sections(klass.__doc__)
    if ours(init):
        for title, names in sections(init.__doc__).items():
            found.setdefault(title, []).extend(names)
    listed = [n for title in PARAMETER_SECTIONS for n in found.get(title, [])]
    attributes = found.get("Attributes", []) if dataclasses.is_dataclass(klass) else []
    return inspect.signature(klass), listed, attributes


CALLABLES = public_callables()


def test_the_walk_finds_the_public_api():
    names = {key.rsplit(".", 1)[-1] for key, _, _ in CALLABLES}
    for expected in ("sampling_sos", "Funnel", "falsify", "solve_trajopt", "plot_rho", "tvlqr"):
        assert expected in names
    assert len(CALLABLES) > 100


def test_every_module_a_notebook_uses_is_checked():
    used = notebook_modules()
    # The walk reads the notebooks: these are used there today (by import or by attribute).
    assert {"edlfunnel", "edlfunnel.funnel", "edlfunnel.funnel.stage", "edlfunnel.funnel.disturbances",
            "edlfunnel.plotting", "edlfunnel.sampled"} <= set(used)
    missing = {module: sorted(books) for module, books in used.items() if module not in MODULES}
    assert not missing, f"modules used by notebooks but not checked here (add them to MODULES): {missing}"


def test_the_module_walk_finds_imports_and_attribute_chains():
    found = code_modules("import edlfunnel as ef\n"
                         "from edlfunnel.funnel.stage import PaperStage\n"
                         "from edlfunnel import plotting\n"
                         "x = ef.funnel.disturbances.paper_disturbance_samples\n"
                         "y = ef.scenarios.dubins(n_knots=3)\n"
                         "z = plotting.plot_rho\n"
                         "w = ef.sampling_sos\n")
    assert found == {"edlfunnel", "edlfunnel.funnel", "edlfunnel.funnel.stage", "edlfunnel.funnel.disturbances",
                     "edlfunnel.scenarios", "edlfunnel.plotting"}
    assert code_modules("import numpy as np\nnp.linalg.norm") == set()


def test_the_parser_reads_numpydoc_entries():
    doc = """Summary.

    Parameters
    ----------
    x, y : float
        Two numbers.
        Not an entry: continues the description.
    *args : tuple
    **kwargs
        Passed on.

    Returns
    -------
    z : float
    """
    found = sections(doc)
    assert found["Parameters"] == ["x", "y", "*args", "**kwargs"]
    assert found["Returns"] == ["z"]
    # And the check it feeds can fail, both ways.
    def f(x, w, *args, **kwargs):
        pass
    names = parameter_names(inspect.signature(f))
    assert set(names) - set(found["Parameters"]) == {"w"}
    assert set(found["Parameters"]) - set(names) == {"y"}


def _cases():
    for key, obj, kind in CALLABLES:
        marks = ()
        if key in KNOWN_GAPS:
            marks = pytest.mark.xfail(strict=True, reason=f"bug: {key} does not document its parameters "
                                                          f"{KNOWN_GAPS[key]} (numpydoc Parameters section)")
        yield pytest.param(key, obj, kind, id=key, marks=marks)


def test_known_gaps_are_public_callables():
    keys = {key for key, _, _ in CALLABLES}
    assert set(KNOWN_GAPS) <= keys, sorted(set(KNOWN_GAPS) - keys)


@pytest.mark.parametrize("key, obj, kind", list(_cases()))
def test_every_parameter_is_documented_and_every_documented_one_exists(key, obj, kind):
    if key in EXEMPT:
        pytest.skip(EXEMPT[key])
    check_documented(key, obj, kind)


def test_a_class_that_cannot_be_inspected_fails_by_name():
    class Opaque(RuntimeError):
        """An exception whose constructor is RuntimeError's: nothing to compare a docstring with."""

    Opaque.__module__ = "edlfunnel.example"
    assert class_contract(Opaque) is None
    with pytest.raises(pytest.fail.Exception, match=r"edlfunnel\.example\.Opaque: its constructor cannot be inspected"):
        check_documented("edlfunnel.example.Opaque", Opaque, "class")


def check_documented(key, obj, kind):
    """Fail, naming ``key``, unless every parameter of ``obj`` is documented and every documented one exists."""
    attributes, allowed = [], set()
    if kind == "class":
        contract = class_contract(obj)
        if contract is None:
            if key in UNINSPECTABLE:
                pytest.skip(UNINSPECTABLE[key])
            pytest.fail(f"{key}: its constructor cannot be inspected (an __init__ from outside edlfunnel, not a "
                        "dataclass): document it in the package's own __init__, or list it in UNINSPECTABLE "
                        "with the reason")
        signature, listed, attributes = contract
        if dataclasses.is_dataclass(obj):
            # A dataclass may list every field, including those not passed to __init__.
            allowed = {field.name for field in dataclasses.fields(obj)}
    else:
        signature = inspect.signature(obj)
        found = sections(obj.__doc__)
        listed = [n for title in PARAMETER_SECTIONS for n in found.get(title, [])]
    required = parameter_names(signature)
    missing = [name for name in required if name not in listed and name not in attributes]
    stale = sorted(documented(listed) - documented(required) - allowed)
    unknown = sorted(name for name in documented(attributes) if name not in allowed and not hasattr(obj, name))
    assert not missing, f"{key}: parameters not documented: {missing}"
    assert not stale, f"{key}: documented but not parameters: {stale}"
    assert not unknown, f"{key}: documented attributes that do not exist: {unknown}"
