"""docs/architecture.md's layers hold: each module imports from layers below or from its
own layer in its own package, the pure cores import nothing of the project outside
their package, and the link layer imports nothing above it."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plant_sim", "autopilot", "bridge")

PURE = {  # layer 1
    "plant_sim.saturation", "plant_sim.coefficients", "plant_sim.dynamics", "plant_sim.disturbance", "plant_sim.plant",
    "autopilot.params", "autopilot.reference", "autopilot.command_filter", "autopilot.rbf", "autopilot.backstepping",
    "autopilot.trigger", "autopilot.los_pid", "autopilot.variants", "autopilot.actuator_model", "autopilot.vehicle",
    "autopilot.guidance", "autopilot.geodesy", "autopilot.modes", "autopilot.parameters", "autopilot.fence",
    "autopilot.battery", "autopilot.estimator", "autopilot.arming", "autopilot.jit",
    "plant_sim.sensors", "plant_sim.thrusters",
    "bridge.config", "bridge.link.frames", "bridge.link.signing", "bridge.link.serialline", "bridge.record", "bridge.stopping", "bridge.progress",
}
FOUNDATION = {"bridge.link.wire", "bridge.link.transport", "bridge.link.endpoints", "bridge.link.budget",
              "bridge.scenario", "bridge.process_common", "bridge.telemetry.session",
              "bridge.telemetry.schemas", "bridge.telemetry.scene", "bridge.telemetry.rosbag"}
ON_THE_WIRE = {"plant_sim.node", "autopilot.node", "autopilot.telemetry", "autopilot.commands",
               "autopilot.mission_protocol", "autopilot.ground_station", "autopilot.gcs_link", "autopilot.gcs_service"}
PROCESSES = {"plant_sim.process", "autopilot.process", "bridge.telemetry.publisher", "bridge.telemetry.logger",
             "bridge.telemetry.view",
             "bridge.link.faultproxy", "bridge.link.fuzz"}
LAYER = {**{m: 1 for m in PURE}, **{m: 2 for m in FOUNDATION}, **{m: 3 for m in ON_THE_WIRE},
         **{m: 4 for m in PROCESSES}}
LINK_LAYER = {"bridge.link.wire", "bridge.link.frames", "bridge.link.signing", "bridge.link.serialline",
              "bridge.link.transport", "bridge.link.budget", "bridge.link.endpoints"}
PACKAGE_INITS = {"plant_sim", "autopilot", "bridge", "bridge.benchmarks", "bridge.link", "bridge.telemetry",
                 "bridge.campaign"}


def _modules() -> dict[str, set[str]]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            deps = set()
            for node in ast.walk(ast.parse(path.read_text())):
                names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)] \
                    if isinstance(node, ast.ImportFrom) and node.module else \
                    [a.name for a in node.names] if isinstance(node, ast.Import) else []
                deps |= {n for n in names if n.split(".")[0] in PACKAGES}
            out[name] = deps
    # `from bridge.link import budget` imports the module bridge.link.budget; `from x import name`, x only
    return {name: {d for d in deps if d in out} for name, deps in out.items()}


def _layer(module: str) -> int:
    return LAYER.get(module, 5)  # everything else is the top


def test_every_module_has_a_documented_place():
    modules = _modules()
    top = {m for m in modules if m not in LAYER and m not in PACKAGE_INITS}
    assert all(m.startswith("bridge.") for m in top), sorted(m for m in top if not m.startswith("bridge."))


def test_imports_point_down_or_to_pure_modules():
    for module, deps in _modules().items():
        for dep in deps - PACKAGE_INITS:
            same_layer_same_package = _layer(dep) == _layer(module) and dep.split(".")[0] == module.split(".")[0]
            assert _layer(dep) < _layer(module) or same_layer_same_package, (module, dep)


def test_pure_cores_stay_inside_their_package():
    for module, deps in _modules().items():
        if module in PURE:
            outside = {d for d in deps if d.split(".")[0] != module.split(".")[0]}
            assert not outside, (module, outside)


def test_the_link_layer_imports_nothing_above_it():
    """The wire format and the links under it import one another and leaves (modules that
    import nothing of the project: autopilot.modes, autopilot.geodesy) only: not the
    vehicle, not the scenario, nothing that imports them back."""
    modules = _modules()
    assert LINK_LAYER <= modules.keys()
    for module in LINK_LAYER:
        for dep in modules[module] - PACKAGE_INITS:
            assert dep in LINK_LAYER or not modules[dep] - PACKAGE_INITS, (module, dep, sorted(modules[dep]))
