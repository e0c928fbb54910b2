"""The package layout's rules (docs/architecture.md): imports point down, no cycles, rclpy only in ros/."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / 'sesc_ros'

# A unit may import itself or a unit of a lower layer, never one of its own layer or above.
LAYERS = {
    'config': 0, 'sample': 0, 'transforms': 0, 'progress': 0,  # plain data and helpers everyone shares
    'allocator': 0,                                            # process settings made on import
    'method': 1, 'ingest': 1,                                  # the method; getting data in
    'outputs': 2,                                              # files and metrics of a result (reads Snapshot)
    'sim': 3, 'datasets': 3,                                   # bag producers
    'calibrate': 4, 'ros': 4,                                  # the two front ends
    'bench': 5,                                                # measures the front ends
    'cli': 6,                                                  # `sesc`: dispatches to all of them
}
ROS_UNITS = {'ros', 'bench'}  # only these may import rclpy (bench drives the node in-process)


def _module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _imports(path: Path) -> list[tuple[str, int]]:
    """Absolute module names imported anywhere in the file (function-level imports included)."""
    mod = _module_name(path)
    package = mod if path.name == '__init__.py' else mod.rpartition('.')[0]
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and getattr(block.test, 'id', '') == 'TYPE_CHECKING' for n in ast.walk(block)}
    out = []
    for node in ast.walk(tree):
        if id(node) in typing_only:  # annotations only, never imported at run time
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[: len(package.split('.')) - node.level + 1]
                target = '.'.join([*base, node.module] if node.module else base)
            else:
                target = node.module or ''
            if node.module is None or (node.level and not node.module):  # from . import x: x may be a module
                out += [(f'{target}.{a.name}', node.lineno) for a in node.names]
            else:
                out.append((target, node.lineno))
    return out


def _unit(module: str) -> str | None:
    parts = module.split('.')
    return parts[1] if parts[0] == 'sesc_ros' and len(parts) > 1 else None


def _graph() -> dict[str, list[tuple[str, int]]]:
    return {_module_name(p): _imports(p) for p in PKG.rglob('*.py')}


def test_every_module_belongs_to_a_layer():
    assert {_unit(m) for m in _graph() if _unit(m)} <= set(LAYERS)


def test_imports_point_down_between_packages():
    bad = []
    for mod, imports in _graph().items():
        src = _unit(mod)
        for target, line in imports:
            dst = _unit(target)
            if src and dst and dst != src and LAYERS[dst] >= LAYERS[src]:
                bad.append(f'{mod}:{line} imports {target} ({src} layer {LAYERS[src]} -> {dst} layer {LAYERS[dst]})')
    assert not bad, '\n'.join(bad)


def test_rclpy_and_ros_messages_only_in_the_ros_front_end():
    ros_roots = ('rclpy', 'rcl_interfaces', 'sensor_msgs', 'geometry_msgs', 'nav_msgs', 'diagnostic_msgs',
                 'std_srvs', 'tf2_msgs')
    bad = [f'{mod}:{line} imports {target}' for mod, imports in _graph().items() for target, line in imports
           if target.split('.')[0] in ros_roots and _unit(mod) not in ROS_UNITS]
    assert not bad, '\n'.join(bad)


def test_no_import_cycles_between_modules():
    graph = _graph()
    mods = set(graph)

    def resolve(target: str) -> str | None:
        while target and target not in mods:
            target = target.rpartition('.')[0]
        return target or None

    edges = {m: {r for t, _ in imps if (r := resolve(t)) and r not in (m, 'sesc_ros')} for m, imps in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                cycle = path[path.index(n):] + [n] if n in path else [m, n]
                raise AssertionError('import cycle: ' + ' -> '.join(cycle))
            if n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])


def test_the_geometry_module_is_the_bottom_of_the_method():
    assert not [t for t, _ in _imports(PKG / 'method' / 'geometry.py') if t.startswith('sesc_ros')]


def test_calibrator_entry_point_imports_neither_rclpy_nor_torch():
    code = 'import sys, sesc_ros.ros.main; print(sorted(m for m in ("rclpy", "torch") if m in sys.modules))'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == '[]'
