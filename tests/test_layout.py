"""The package's layout: imports point one way between the pipeline's rooms, and every
run-control default has one home (``RunControl``) that every entry point reads."""

import ast
import inspect
import pathlib

import jaxcrush as jc
from jaxcrush.cli import build_parser
from jaxcrush.study.config import SCHEMA

PACKAGE = pathlib.Path(jc.__file__).parent

# Room -> the rooms (and top-level modules) it may import from. Top-level _params, _scene,
# _result and _version import nothing of the package but the argument checks (_checks), which
# import nothing; every room may use the checks.
ALLOWED = {
    "_checks": set(), "_params": {"_checks"}, "_scene": {"_checks"}, "_result": {"_checks"}, "_version": set(),
    "grain": {"grain", "_checks"},
    "dynamics": {"dynamics"},
    "model": {"model", "grain", "dynamics", "_params", "_scene", "_checks"},
    "io": {"io", "grain", "_params", "_scene", "_result", "_version", "_checks"},
    "run": {"run", "model", "dynamics", "grain", "io", "_params", "_scene", "_result", "_checks"},
    "study": {"study", "run", "model", "grain", "io", "_params", "_scene", "_result", "_version", "_checks"},
}


def _imports(path: pathlib.Path) -> set[str]:
    """The package modules ``path`` imports (dotted, relative to the package)."""
    own = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if own[-1] == "__init__":
        own = own[:-1] + ["__init__"]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = own[:len(own) - node.level]
            target = base + (node.module.split(".") if node.module else [])
            names = [a.name for a in node.names]
            # "from . import vec" names modules, "from .vec import x" one module.
            out.update(".".join(target + [n]) if not node.module else ".".join(target) for n in names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxcrush"):
            out.add(node.module.removeprefix("jaxcrush").lstrip("."))
    return {m for m in out if m}


def _modules():
    return {".".join(p.relative_to(PACKAGE).with_suffix("").parts): p for p in PACKAGE.rglob("*.py")}


def test_imports_point_one_way():
    wrong = []
    for name, path in _modules().items():
        room = name.split(".")[0]
        if room in ("__init__", "cli"):
            continue
        for target in _imports(path):
            if target.split(".")[0] not in ALLOWED[room]:
                wrong.append(f"{name} imports {target}")
    assert not wrong, wrong


def test_no_import_cycle():
    modules = _modules()
    graph = {name: {t for t in _imports(path) if t in modules and t != name} for name, path in modules.items()}
    state: dict[str, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join(trail + [node, nxt]))
            if nxt not in state:
                visit(nxt, trail + [node])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [])


def test_run_control_defaults_have_one_home():
    control = jc.RunControl()
    for entry in (jc.simulate, jc.simulate_ensemble):
        sig = inspect.signature(entry).parameters
        for field in ("max_displacement", "stop_after_peak", "record_interval", "records_per_chunk", "max_steps"):
            assert sig[field].default == getattr(control, field), (entry.__name__, field)
    for field in ("max_displacement", "stop_after_peak", "record_interval", "records_per_chunk"):
        assert SCHEMA["run"][field][1] == getattr(control, field), field
    for command in ("run", "info"):
        assert build_parser().parse_args([command]).max_displacement == control.max_displacement
    assert inspect.signature(jc.fmax_and_grad).parameters["record_interval"].default == control.record_interval
