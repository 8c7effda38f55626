"""Layering: the import graph of the package is acyclic and layered, the numeric core imports
neither ROS nor rosbags, and the offline path stays lean."""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys

import pytest
from support import BAGS

PACKAGE = Path(__file__).resolve().parents[1] / 'fayet_ros'

# docs/architecture.md: each module's layer; a module imports only from its own layer or
# below (the adapters never import each other, except the demo starting the others, the
# fleet taking fayet_identify's pipeline options from the cli, and fayet_excite its parser);
# a subpackage's modules are in the subpackage's layer unless named on their own
LAYERS = {
    'core': ['layout', 'inertia', 'fayet', 'rotations', 'sums', 'priors', 'solvers',
             'uncertainty', 'estimator', 'residuals', 'stages', 'kinematics', 'cdr', 'simulate',
             'transforms', 'robot', 'tf', 'simulate_arm', 'excite', 'excite.motion',
             'excite.fourier', 'excite.design', 'excite.static', 'excite.markers'],
    'pipeline': ['pipeline'],
    'io': ['damage', 'bag_fast', 'salvage', 'bag_source', 'bag', 'bag_robot', 'urdf',
           'offline', 'prior_files', 'live_robot', 'saving', 'parameters', 'excite.trajectory'],
    'report': ['report'],
    'adapters': ['console', 'cli', 'node', 'play', 'demo', 'fleet', 'excite.cli',
                 'excite.publish'],
}  # fmt: skip
RANK = {module: rank for rank, names in enumerate(LAYERS.values()) for module in names}
ROS = (
    'rclpy',
    'rosbags',
    'geometry_msgs',
    'std_msgs',
    'diagnostic_msgs',
    'rcl_interfaces',
    'builtin_interfaces',
    'std_srvs',
    'rosgraph_msgs',
    'sensor_msgs',
)


# the fleet's engine, tables and progress bar: nothing else may load them
FLEET_ONLY = ('dask', 'distributed', 'pyarrow', 'tqdm')
# the only ROS in fayet_excite: the --publish module, which its command line imports for
# --publish alone
EXCITE_ROS = 'excite.publish'
ROS_MESSAGES = ('trajectory_msgs', 'visualization_msgs')


def _modules() -> list[str]:
    """Every module of the package, dotted below it (``stages.align``)."""
    names = []
    for path in PACKAGE.rglob('*.py'):
        parts = path.relative_to(PACKAGE).with_suffix('').parts
        if parts[-1] == '__init__':
            parts = parts[:-1]
        if parts:
            names.append('.'.join(parts))
    return sorted(names)


def _layer(module: str) -> int:
    """A module's own layer, else its subpackage's."""
    return RANK[module] if module in RANK else RANK[module.split('.')[0]]


def _imports(module: str) -> set[str]:
    """Every module imported anywhere in the file (top level or inside functions)."""
    path = PACKAGE / (module.replace('.', '/') + '.py')
    if not path.exists():
        path = PACKAGE / module.replace('.', '/') / '__init__.py'
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f'{node.module}.{a.name}' for a in node.names}
    return names


def _internal(module: str) -> set[str]:
    """The package's modules that ``module`` imports."""
    known = set(_modules())
    deps = set()
    for name in _imports(module):
        if name.startswith('fayet_ros.'):
            dotted = name[len('fayet_ros.') :]
            # `from fayet_ros.stages import align` names a module; `... import Foo` does not
            while dotted and dotted not in known:
                dotted = dotted.rpartition('.')[0]
            if dotted:
                deps.add(dotted)
    return deps - {module}


def test_every_module_has_a_layer():
    named = {m if m in RANK else m.split('.')[0] for m in _modules()}
    assert named == set(RANK), named ^ set(RANK)


def test_the_import_graph_is_acyclic_and_layered():
    graph = {m: _internal(m) for m in _modules()}
    for module, deps in graph.items():
        for dep in deps:
            assert _layer(dep) <= _layer(module), f'{module} imports {dep}, a layer above'
    # depth-first search for a cycle, imports inside functions included
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in graph[m]:
            assert state.get(d) != 1, f'import cycle: {" -> ".join([*path, m, d])}'
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


BELOW_ADAPTERS = [m for m in _modules() if _layer(m) < RANK['cli'] and not m.startswith('bag')]


@pytest.mark.parametrize('module', BELOW_ADAPTERS)
def test_no_ros_below_the_adapters(module):
    # rosbags only in fayet_ros.bag, rclpy and messages only in the adapters
    assert not {n for n in _imports(module) if n.split('.')[0] in ROS}


@pytest.mark.parametrize('module', [m for m in _modules() if m != 'fleet'])
def test_dask_is_imported_by_the_fleet_alone(module):
    assert not {n for n in _imports(module) if n.split('.')[0] in FLEET_ONLY}


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, '-c', f'{code}\nimport sys\nprint(" ".join(sorted(sys.modules)))'],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(out.stdout.split())


@pytest.mark.parametrize('module', LAYERS['core'] + LAYERS['pipeline'] + ['report'])
def test_core_module_loads_no_ros(module):
    mods = _modules_after(f'import fayet_ros.{module}')
    assert not {m for m in mods if m.split('.')[0] in ROS}


@pytest.mark.parametrize('module', [m for m in _modules() if m.startswith('excite')])
def test_excite_imports_rclpy_in_its_publish_module_alone(module):
    ros = {n for n in _imports(module) if n.split('.')[0] in ROS + ROS_MESSAGES}
    if module == EXCITE_ROS:
        assert {'rclpy', 'trajectory_msgs.msg', 'sensor_msgs.msg'} <= ros
    else:
        assert not ros, f'{module} imports {ros}'


def test_fayet_excite_designs_without_ros():
    # the whole command line up to the files, without --publish: no rclpy nor messages loaded
    # (rosbags is: --robot-description reads a bag)
    mods = _modules_after('import fayet_ros.excite.cli')
    rclpy = set(ROS + ROS_MESSAGES) - {'rosbags'}
    assert not {m for m in mods if m.split('.')[0] in rclpy}


def test_an_offline_run_stays_lean():
    # scipy.signal alone costs 1.4 s of start-up here, longer than a whole offline run;
    # numpy.ma (imported by the first numpy.median/unique call) 13 ms; matplotlib 0.3 s
    code = (
        'import contextlib, io\n'
        'from fayet_ros.cli import identify_main\n'
        'with contextlib.redirect_stdout(io.StringIO()):\n'
        f'    assert identify_main([{str(BAGS / "payload_noisy")!r}, "--json"]) == 0'
    )
    mods = _modules_after(code)
    assert not {m for m in mods if m.split('.')[0] in ('scipy', 'rclpy', 'matplotlib', 'trimesh')}
    assert 'numpy.ma' not in mods
    # the fleet's dependencies cost fayet_identify nothing (distributed alone: 0.3 s)
    assert not {m for m in mods if m.split('.')[0] in FLEET_ONLY}


def test_the_node_starts_without_the_fleet():
    mods = _modules_after('import fayet_ros.node, fayet_ros.play')
    assert 'rclpy' in mods  # what it needs, and not what the fleet needs
    assert not {m for m in mods if m.split('.')[0] in FLEET_ONLY}
