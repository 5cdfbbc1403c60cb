"""The packages' layers (docs/ARCHITECTURE.md), read from the code's own imports with :mod:`ast`.

* no import circle between modules (imports inside functions count: a lazy import hides a circle, it does not
  break it; ``TYPE_CHECKING`` blocks do not);
* no private name (``_x``) imported from another module;
* the layers: the model (``ebtas_mav``, its command line apart) imports neither ``mission_export`` nor
  ``sitl_mock`` nor MAVLink I/O (pymavlink, mavsdk); the mock never imports the exporter and client
  (``mission_export``) nor MAVSDK; the exporter never imports the mock; only the command line imports it;
* every skip in the suite names a reason that holds in CI: no test is skipped because a project module or a
  declared dependency is missing.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ebtas_mav", "mission_export", "sitl_mock")
MAVLINK_IO = ("pymavlink", "mavsdk")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            inside.update(id(n) for n in ast.walk(node))
    return inside


def _imports(module: str) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) for every import of ``module``, lazy ones included."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    skip = _type_checking_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                full = f"{target}.{a.name}"
                out.append((full, None) if full in MODULES else (target, a.name))
    return out


def _project_module(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _graph() -> dict[str, set[str]]:
    graph = {}
    for m in MODULES:
        targets = {_project_module(t) for t, _ in _imports(m) if t.split(".")[0] in PACKAGES}
        graph[m] = {t for t in targets if t is not None and t != m}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_checker_finds_a_circle_and_a_private_import():
    """The rules below are only as good as the checker: it must see a circle and a lazy private import."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    tree = ast.parse("def f():\n    from .planner import _order\n")
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]
    assert names == ["_order"]
    assert "ebtas_mav.cli" in MODULES and "mission_export.gcs.mission" in MODULES and len(MODULES) > 60


def test_no_import_circle_between_modules():
    assert _cycles(_graph()) == []


def test_no_private_name_is_imported_from_another_module():
    bad = [f"{m} imports {name} from {t}" for m in MODULES for t, name in _imports(m)
           if name and name.startswith("_") and not name.startswith("__") and _project_module(t) not in (None, m)]
    assert bad == []


def test_imports_follow_the_layers():
    bad = []
    for m in MODULES:
        layer = m.split(".")[0]
        for target, _ in _imports(m):
            top = target.split(".")[0]
            if target.startswith("ebtas_mav.cli") and not m.startswith("ebtas_mav.cli"):
                bad.append(f"{m} -> {target} (only the command line imports the command line)")
            if m.startswith("ebtas_mav.cli"):
                continue
            if layer == "ebtas_mav" and (top in ("mission_export", "sitl_mock") or top in MAVLINK_IO):
                bad.append(f"{m} -> {target} (the model imports no exporter, mock or MAVLink I/O)")
            if layer == "sitl_mock" and (top == "mission_export" or top == "mavsdk"):
                bad.append(f"{m} -> {target} (the mock must take any client, not import ours)")
            if layer == "mission_export" and top == "sitl_mock":
                bad.append(f"{m} -> {target} (the exporter flies real vehicles, not only the mock)")
    assert bad == []


def _dependencies() -> set[str]:
    text = (ROOT / "pyproject.toml").read_text()
    names = re.findall(r'^\s*"([A-Za-z0-9_.\-]+)(?:\[[^\]]*\])?\s*[<>=!~]', text, flags=re.M)
    imports = {"pyyaml": "yaml", "tomli-w": "tomli_w", "dask": "dask", "mavproxy": "MAVProxy"}
    return {imports.get(n.lower(), n.lower().replace("-", "_")) for n in names} | {"distributed"}


def test_no_test_is_skipped_for_a_module_the_project_installs():
    deps = _dependencies() | set(PACKAGES)
    assert {"pymavlink", "mavsdk", "cvxpy", "distributed"} <= deps
    bad = []
    for path in (ROOT / "tests").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and ast.unparse(node.func).endswith("importorskip") and node.args:
                name = ast.literal_eval(node.args[0]) if isinstance(node.args[0], ast.Constant) else "?"
                if name.split(".")[0] in deps:
                    bad.append(f"{path.relative_to(ROOT)}: importorskip({name!r})")
            if isinstance(node, ast.Call) and ast.unparse(node.func) in ("pytest.skip", "pytest.mark.skipif"):
                text = ast.unparse(node)
                if re.search(r"\b(yet|not built|until|wired|wiring)\b", text):
                    bad.append(f"{path.relative_to(ROOT)}: {text[:80]}")
    assert bad == []


def test_no_service_of_the_mock_imports_the_vehicle():
    """The mock's vehicle composes its services; no service imports it (they see it through sitl_mock.services)."""
    for name in ("commands", "telemetry", "mission_service", "param_service", "link", "energy", "data_model",
                 "services", "clock"):
        targets = {t for t, _ in _imports(f"sitl_mock.{name}")}
        assert "sitl_mock.vehicle" not in targets, name


def test_the_vehicle_satisfies_the_service_protocols():
    from sitl_mock.config import VehicleConfig
    from sitl_mock.services import CommandTarget, TelemetrySource
    from sitl_mock.vehicle import MockVehicle

    v = MockVehicle(VehicleConfig(port=0))
    try:
        for protocol in (CommandTarget, TelemetrySource):
            members = [m for m in vars(protocol) if not m.startswith("_")] + list(protocol.__annotations__)
            missing = [m for m in members if not hasattr(v, m)]
            assert not missing, (protocol.__name__, missing)
    finally:
        v.link.close()


def test_the_probe_ground_station_is_independent_of_the_mock():
    """``sitl_mock.probe`` checks the mock from outside: it imports no other sitl_mock module nor our client."""
    targets = {t.split(".")[0] if not t.startswith("sitl_mock") else t for t, _ in _imports("sitl_mock.probe")}
    assert not {t for t in targets if t.startswith("sitl_mock") or t == "mission_export"}, targets


def test_tests_and_benchmarks_do_not_import_each_other_through_sys_path():
    """What tests and benchmarks share lives in the packages (``ebtas_mav.handmade``, ``sitl_mock.probe``,
    ``mission_export.recorded_flights``): no test edits ``sys.path``, no benchmark puts ``tests/`` on it."""
    bad = []
    for tree, forbidden in (("tests", r"sys\.path\.\w+\("), ("benchmarks", r"sys\.path\.\w+\(.*tests")):
        for path in (ROOT / tree).rglob("*.py"):
            for k, line in enumerate(path.read_text().splitlines(), 1):
                if re.search(forbidden, line) and path.name != "test_layering.py":
                    bad.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    assert bad == []
