"""The layering, read from the source: every import of every module (function-local ones included).

Layers, lowest first: kinematics <- cueing <- aircraft <- app. A module imports its own layer or
lower ones, never a higher one; no two modules import each other, directly or round a circle; the
pure layers (kinematics, cueing) import no simulator, autopilot link, view or clock.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("kinematics", "cueing", "aircraft", "app")
#: what the pure layers must not import (top-level module names)
PURE = ("kinematics", "cueing")
FORBIDDEN_IN_PURE = ("jsbsim", "pymavlink", "viser", "time")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for layer in LAYERS for p in sorted((ROOT / layer).rglob("*.py"))}


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, int]]:
    """``(imported module, line)`` for every import statement in the file, anywhere in it. A
    ``from package import x`` names ``package.x`` when that is a module of ours."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((sub if sub in MODULES else target, node.lineno))
    return out


def _own(target: str) -> str | None:
    """The module of ours an import lands in (``app.sources.IteratorSource`` -> ``app.sources``)."""
    parts = target.split(".")
    for k in range(len(parts), 0, -1):
        candidate = ".".join(parts[:k])
        if candidate in MODULES:
            return candidate
    return None


GRAPH: dict[str, set[str]] = {
    name: {own for target, _ in _imports(name, path) if (own := _own(target)) is not None and own != name} for name, path in MODULES.items()
}


def _layer(module: str) -> int:
    return LAYERS.index(module.split(".")[0])


def test_the_tree_is_found():
    assert {"kinematics.polarstar", "cueing.pipeline", "aircraft.logs", "app.run", "app.bus"} <= set(MODULES)
    assert "app.bus" in GRAPH["app.dashboard.panel"] and "cueing.types" in GRAPH["app.bus"]  # the parser sees imports


def _upward(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} imports {t}" for m, targets in graph.items() for t in targets if _layer(t) > _layer(m))


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: Tarjan's strongly connected components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


def test_no_module_imports_a_higher_layer():
    assert _upward(GRAPH) == []


def test_no_import_circle_between_modules():
    assert _circles(GRAPH) == []


#: the dashboard package (app/dashboard/) and what of the app it may reach, directly or through what it
#: imports: the bus (commands, frames, status, the views' protocols), the loop (its own refresh loop) and
#: app.sources, only for ``LogReplay``: the source factory the replay field posts, which the runtime
#: recognises to check its path against the log folder (app.sources itself sits on the bus), and
#: app.priority (a leaf: the bridge thread's SCHED_FIFO request). The layers below the app (aircraft,
#: cueing, kinematics) are open to it, as to every app module.
DASHBOARD = "app.dashboard"
DASHBOARD_MAY_REACH = frozenset({"app.bus", "app.loop", "app.priority", "app.sources"})


def _in_dashboard(module: str) -> bool:
    return module == DASHBOARD or module.startswith(DASHBOARD + ".")


def _dashboard_reaches_outside(graph: dict[str, set[str]]) -> list[str]:
    """The app modules outside the dashboard package that it imports, directly or round about
    (following every import of ours from the package), beyond :data:`DASHBOARD_MAY_REACH`."""
    seen: set[str] = set()
    todo = [m for m in graph if _in_dashboard(m)]
    while todo:
        m = todo.pop()
        for t in graph.get(m, ()):
            if t not in seen:
                seen.add(t)
                todo.append(t)
    return sorted(t for t in seen if t.split(".")[0] == "app" and not _in_dashboard(t) and t not in DASHBOARD_MAY_REACH)


def test_the_dashboard_is_a_package_of_its_own():
    assert {"app.dashboard", "app.dashboard.panel", "app.dashboard.plots", "app.dashboard.scene", "app.dashboard.access", "app.dashboard.process"} <= set(MODULES)
    assert not any(m.startswith("app.dashboard_") for m in MODULES)  # the old flat modules are gone
    assert "app.dashboard.panel" in GRAPH["app.dashboard"] and "app.bus" in GRAPH["app.dashboard.process"]


def test_the_dashboard_depends_on_the_bus_and_the_loop_only():
    """Never app.runtime, app.run, app.commands (nor app.rig, app.recording, app.cuecsv, ...): not even through a module it imports."""
    assert _dashboard_reaches_outside(GRAPH) == []


def test_the_dashboard_check_sees_a_direct_and_a_round_about_import_of_the_runtime():
    direct = {m: set(t) for m, t in GRAPH.items()}
    direct["app.dashboard.plots"] = direct["app.dashboard.plots"] | {"app.runtime"}
    assert "app.runtime" in _dashboard_reaches_outside(direct)
    via = {m: set(t) for m, t in GRAPH.items()}
    via["app.sources"] = via["app.sources"] | {"app.commands.common"}  # the package imports app.sources
    assert "app.commands.common" in _dashboard_reaches_outside(via)
    assert _dashboard_reaches_outside({**GRAPH, "app.dashboard.scene": GRAPH["app.dashboard.scene"] | {"app.cuecsv"}}) == ["app.cuecsv", "app.float_text"]  # and what it imports


@pytest.mark.parametrize("name", sorted(m for m in MODULES if m.split(".")[0] in PURE))
def test_the_pure_layers_import_no_simulator_link_view_or_clock(name):
    bad = [(t, line) for t, line in _imports(name, MODULES[name]) if t.split(".")[0] in FORBIDDEN_IN_PURE]
    assert bad == []


def test_the_checks_see_a_circle_round_three_modules_and_an_upward_import():
    graph = {m: set(t) for m, t in GRAPH.items()}
    graph["app.bus"] = graph["app.bus"] | {"app.run"}  # app.run -> ... -> app.bus -> app.run
    graph["aircraft.logs"] = graph["aircraft.logs"] | {"app.cuecsv"}
    assert any({"app.bus", "app.run"} <= set(c) for c in _circles(graph))
    assert _upward(graph) == ["aircraft.logs imports app.cuecsv"]


def test_the_rig_side_and_mavlink_are_packages_with_no_old_module_left():
    assert {"app.rig.output", "app.rig.options", "app.rig.motor_datagram", "app.rig.motor_udp", "app.rig.yawvr.codec",
            "app.rig.yawvr.discovery", "app.rig.yawvr.session", "app.rig.yawvr.output"} <= set(MODULES)
    assert {"aircraft.mavlink.link", "aircraft.mavlink.connection", "aircraft.mavlink.dialect", "aircraft.mavlink.decoder",
            "aircraft.mavlink.receiver", "aircraft.mavlink.stats"} <= set(MODULES)
    assert not {"app.yawvr", "app.motor_output", "app.sinks", "aircraft.mavlink_source", "aircraft.mavlink_link"} & set(MODULES)


def test_every_rig_output_has_the_members_of_the_one_rig_output_interface():
    from app.rig.motor_udp import MotorUdpOutput
    from app.rig.output import RigOutput
    from app.rig.yawvr.output import YawVrOutput

    members = {m for m in vars(RigOutput) if not m.startswith("_")} | set(RigOutput.__annotations__)
    assert members == {"name", "fault", "write", "mark_fault", "status", "close"}
    for cls in (MotorUdpOutput, YawVrOutput):
        assert all(hasattr(cls, m) for m in members), cls


def test_the_pure_rig_codecs_open_no_socket_and_read_no_clock():
    for name in ("app.rig.motor_datagram", "app.rig.yawvr.codec", "aircraft.mavlink.decoder", "aircraft.mavlink.stats"):
        assert [t for t, _ in _imports(name, MODULES[name]) if t.split(".")[0] in ("socket", "time", "threading")] == [], name


#: the most lines a function (a def, with its docstring and body) or a module of the four packages
#: may have: a newcomer reads a function on one screen, a module in one sitting
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 700


def _long_functions(name: str, path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    return [
        f"{name}.{node.name} (line {node.lineno}): {node.end_lineno - node.lineno + 1} lines"
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]


def test_no_function_is_longer_than_80_lines_and_no_module_longer_than_700():
    long_functions = [f for name, path in MODULES.items() for f in _long_functions(name, path)]
    long_modules = [f"{name}: {n} lines" for name, path in MODULES.items() if (n := path.read_text(encoding="utf-8").count("\n")) > MAX_MODULE_LINES]
    assert not long_functions and not long_modules, "\n".join(long_functions + long_modules)


def test_the_length_check_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(MAX_FUNCTION_LINES))
    (tmp_path / "m.py").write_text(f"def f():\n{body}\n    return x0\n", encoding="utf-8")
    assert _long_functions("m", tmp_path / "m.py") == [f"m.f (line 1): {MAX_FUNCTION_LINES + 2} lines"]
