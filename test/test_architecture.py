"""Layering: the package's subpackages are its architecture. Imports go one way, down the list
below, the graph is acyclic, ROS, rosbags and the fleet's engine stay in their subpackages, the
numeric core needs numpy alone, and docs/architecture.md lists what is here."""

from __future__ import annotations

import ast
from pathlib import Path
import re
import subprocess
import sys

import pytest
from support import BAGS, REPO

PACKAGE = REPO / 'fayet_ros'

#: bottom to top; a module imports only from its own subpackage or from one listed before it
LAYERS = ['core', 'preprocess', 'bag', 'robot', 'sim', 'excite', 'pipeline', 'report', 'ros',
          'cli']  # fmt: skip
#: modules directly in fayet_ros/: the shared words of errors and the lazy exports (below
#: everything), the public API and the console scripts' entry points (above everything)
ROOT_BELOW = ['_exports', 'errors']
ROOT_ABOVE = ['__init__', 'console']
ROS = ('rclpy', 'geometry_msgs', 'std_msgs', 'diagnostic_msgs', 'rcl_interfaces',
       'builtin_interfaces', 'std_srvs', 'rosgraph_msgs', 'sensor_msgs', 'trajectory_msgs',
       'visualization_msgs', 'rosidl_runtime_py')  # fmt: skip
FLEET_ONLY = ('dask', 'distributed', 'pyarrow', 'tqdm')
STDLIB = set(sys.stdlib_module_names)


def _modules() -> list[str]:
    """Every module of the package, dotted below it (``core.sums``, ``bag`` for its
    ``__init__``, ``__init__`` for the package's own)."""
    names = []
    for path in PACKAGE.rglob('*.py'):
        parts = path.relative_to(PACKAGE).with_suffix('').parts
        if parts[-1] == '__init__' and len(parts) > 1:
            parts = parts[:-1]
        names.append('.'.join(parts))
    return sorted(names)


def _rank(module: str) -> float:
    top = module.split('.')[0]
    if top in ROOT_BELOW:
        return -1
    if top in ROOT_ABOVE:
        return len(LAYERS)
    return LAYERS.index(top)


def _path(module: str) -> Path:
    path = PACKAGE / (module.replace('.', '/') + '.py')
    return path if path.exists() else PACKAGE / module.replace('.', '/') / '__init__.py'


def _imports(module: str) -> set[str]:
    """Every module imported anywhere in the file (top level, inside functions, under
    TYPE_CHECKING), with ``from a import b`` also as ``a.b``."""
    names = set()
    for node in ast.walk(ast.parse(_path(module).read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names |= {f'{node.module}.{a.name}' for a in node.names}
    return names


def _internal(module: str) -> set[str]:
    """The package's modules that ``module`` imports (``from fayet_ros.bag import cdr`` names
    the module ``bag.cdr``, not the package ``bag``)."""
    known = set(_modules())
    deps = set()
    for node in ast.walk(ast.parse(_path(module).read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            subs = [f'{node.module}.{a.name}' for a in node.names]
            modules = [n for n in subs if n.removeprefix('fayet_ros.') in known]
            names = modules if len(modules) == len(subs) else [node.module, *modules]
        else:
            continue
        for name in names:
            if name.startswith('fayet_ros.'):
                dotted = name[len('fayet_ros.') :]
                while dotted and dotted not in known:
                    dotted = dotted.rpartition('.')[0]
                if dotted:
                    deps.add(dotted)
    return deps - {module}


def _third_party(module: str) -> set[str]:
    tops = {n.split('.')[0] for n in _imports(module)}
    return tops - STDLIB - {'fayet_ros', '__future__'}


def test_every_module_is_in_a_layer():
    for module in _modules():
        top = module.split('.')[0]
        assert top in LAYERS or top in ROOT_BELOW + ROOT_ABOVE, module


def test_at_most_six_modules_directly_in_the_package():
    assert len(list(PACKAGE.glob('*.py'))) <= 6


def test_the_import_graph_is_acyclic_and_layered():
    graph = {m: _internal(m) for m in _modules()}
    for module, deps in graph.items():
        for dep in deps:
            assert _rank(dep) <= _rank(module), f'{module} imports {dep}, a layer above'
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


@pytest.mark.parametrize('module', _modules())
def test_each_dependency_in_its_room(module):
    tops = _third_party(module)
    top = module.split('.')[0]
    if top != 'ros':
        assert not tops & set(ROS), f'{module}: rclpy and messages are for fayet_ros.ros'
    if top != 'bag':
        assert not tops & {'rosbags', 'mcap', 'apsw'}, f'{module}: storage is for fayet_ros.bag'
    if not module.startswith('cli.fleet'):
        assert not tops & set(FLEET_ONLY), f'{module}: the fleet engine is for cli/fleet*.py'
    if top == 'core':
        assert tops <= {'numpy'}, f'{module}: the core is numpy alone ({tops})'


#: bag modules allowed to import rosbags' internals (none: the MCAP index is read with mcap)
KNOWN_PRIVATE: set[str] = set()


@pytest.mark.parametrize(
    'module', [m for m in _modules() if m.split('.')[0] == 'bag' and m not in KNOWN_PRIVATE]
)
def test_no_private_rosbags_module(module):
    private = [
        n
        for n in _imports(module)
        if n.startswith('rosbags.')
        and (any(part.startswith('_') for part in n.split('.')) or '.storage' in n)
    ]
    assert not private, f'{module} imports rosbags internals: {private}'


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, '-c', f'{code}\nimport sys\nprint(" ".join(sorted(sys.modules)))'],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return set(out.stdout.split())


@pytest.mark.parametrize('package', ['core', 'preprocess', 'robot', 'pipeline', 'report'])
def test_a_subpackage_loads_no_ros(package):
    mods = _modules_after(
        '\n'.join(f'import fayet_ros.{m}' for m in _modules() if m.split('.')[0] == package)
    )
    assert not {m for m in mods if m.split('.')[0] in (*ROS, 'rosbags')}


def test_an_offline_run_stays_lean():
    code = (
        'import contextlib, io\n'
        'from fayet_ros.cli.identify import identify_main\n'
        'with contextlib.redirect_stdout(io.StringIO()):\n'
        f'    assert identify_main([{str(BAGS / "payload_noisy")!r}, "--json"]) == 0'
    )
    mods = _modules_after(code)
    assert not {m for m in mods if m.split('.')[0] in ('scipy', 'rclpy', 'matplotlib', 'trimesh')}
    assert 'numpy.ma' not in mods
    assert not {m for m in mods if m.split('.')[0] in FLEET_ONLY}
    # without a robot input or a prior: no URDF, TF, meshes or XML
    assert not {m for m in mods if m.startswith(('fayet_ros.robot', 'xml.'))}
    assert 'fayet_ros.pipeline.prior_files' not in mods
    assert 'fayet_ros.pipeline.robot_input' not in mods


def test_a_sqlite_bag_is_read_without_the_mcap_library():
    code = (
        'import contextlib, io\n'
        'from fayet_ros.cli.identify import identify_main\n'
        'out = io.StringIO()\n'
        'with contextlib.redirect_stdout(out):\n'
        f'    identify_main([{str(BAGS / "payload_world_noisy")!r}, "--wrench-frame", "world",'
        ' "--json"])\n'
        'assert \'"mass"\' in out.getvalue()'
    )
    mods = _modules_after(code)
    assert 'fayet_ros.bag.source' in mods
    assert not {m for m in mods if m.split('.')[0] == 'mcap' or m == 'fayet_ros.bag.mcap_index'}


def test_fayet_identify_help_imports_neither_numpy_nor_the_pipeline():
    # the console script's own path: fayet_ros.console.identify with the script's argv
    code = (
        'import contextlib, io, sys\n'
        'from fayet_ros.console import identify\n'
        'sys.argv = ["fayet_identify", "--help"]\n'
        'out = io.StringIO()\n'
        'with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):\n'
        '    identify()\n'
        'assert "--cutoff HZ" in out.getvalue() and "exit status" in out.getvalue()'
    )
    mods = _modules_after(code)
    assert 'fayet_ros.cli.identify' in mods
    heavy = ('numpy', 'rosbags', 'yaml', 'mcap', 'apsw', 'scipy', 'matplotlib', 'trimesh')
    assert not {m for m in mods if m.split('.')[0] in heavy}
    assert not {m for m in mods if m.split('.')[0] == 'fayet_ros' and m.count('.') >= 1} - {
        'fayet_ros._exports',
        'fayet_ros.console',
        'fayet_ros.errors',
        'fayet_ros.cli',
        'fayet_ros.cli.identify',
        'fayet_ros.cli.options',
        'fayet_ros.pipeline',
        'fayet_ros.pipeline.settings_table',
    }


def test_the_node_starts_without_the_fleet_or_rosbags():
    mods = _modules_after('import fayet_ros.ros.node, fayet_ros.ros.play')
    assert 'rclpy' in mods
    assert not {m for m in mods if m.split('.')[0] in FLEET_ONLY}


def test_exports_resolve_and_match_their_type_checking_imports():
    for init in PACKAGE.rglob('__init__.py'):
        tree = ast.parse(init.read_text())
        typed = {
            a.asname or a.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith('fayet_ros.')
            for a in node.names
        }
        dotted = '.'.join(('fayet_ros', *init.relative_to(PACKAGE).parent.parts))
        mod = __import__(dotted, fromlist=['__all__'])
        for name in getattr(mod, '__all__', []):
            assert getattr(mod, name) is not None, f'{dotted}.{name}'
            assert name in typed, f'{dotted}.{name} is exported but not imported for mypy'


def test_the_architecture_page_lists_every_subpackage_and_module():
    page = (REPO / 'docs' / 'architecture.md').read_text()
    listed = set(re.findall(r'`(?:fayet_ros/)?([a-z_]+(?:/[a-z_]+)*\.py)`', page))
    for module in _modules():
        if _path(module).name == '__init__.py':
            continue
        path = module.replace('.', '/') + '.py'
        assert path in listed, f'docs/architecture.md does not list {path}'
    order = [m for m in re.findall(r'^\| `([a-z]+)/` \|', page, re.M)]
    assert order == LAYERS, f'docs/architecture.md lists the layers as {order}'
