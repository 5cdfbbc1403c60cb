"""The mock's modules import one way: the vehicle composes its services, no service imports the vehicle."""
import ast
from pathlib import Path

import sitl_mock

PACKAGE = Path(sitl_mock.__file__).parent


def _imports(path: Path) -> set[str]:
    """Every module a file imports, TYPE_CHECKING blocks included (relative imports as '.name')."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            out.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
    return out


def test_no_service_imports_the_vehicle():
    for name in ("commands", "telemetry", "mission_service", "param_service", "link", "energy", "data_model",
                 "services"):
        imports = _imports(PACKAGE / f"{name}.py")
        assert ".vehicle" not in imports and "sitl_mock.vehicle" not in imports, name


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
