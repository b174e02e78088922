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

import dataclasses
import importlib
import inspect
import re

import pytest

#: Every public module; ``plotting`` is imported lazily by ``edlfunnel``, so it is imported
#: explicitly here, and so are the modules of the benchmark suite beside the library.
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
    "edlfunnel.sweep",
    "edlfunnel.progress",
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


@pytest.mark.parametrize("key, obj, kind", CALLABLES, ids=[key for key, _, _ in CALLABLES])
def test_every_parameter_is_documented_and_every_documented_one_exists(key, obj, kind):
    if key in EXEMPT:
        pytest.skip(EXEMPT[key])
    attributes, allowed = [], set()
    if kind == "class":
        contract = class_contract(obj)
        if contract is None:
            return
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
