"""The words of an error at the package's edges: an exception in one line, and what to
install when an optional dependency is missing."""

from __future__ import annotations

__all__ = ['missing_dependency', 'one_line']

ROS_HINT = (
    "ROS 2 Jazzy's rclpy and message packages: pip install 'fayet_ros[ros]' (the PyPI "
    'wheels, see README), or source a ROS 2 Jazzy installation'
)
# the top-level module not found -> what to install (pip names; extras of setup.py)
HINTS = {
    'matplotlib': "matplotlib (for --plot): pip install 'fayet_ros[plot]'",
    'trimesh': "trimesh (for meshes and point clouds): pip install 'fayet_ros[shapes]'",
    'yaml': 'pyyaml: pip install pyyaml',
    'urdf_parser_py': 'urdf_parser_py (robot models): pip install urdf-parser-py',
    'mcap': 'mcap (to salvage a damaged .mcap): pip install mcap',
    'apsw': 'apsw (to salvage a damaged .db3): pip install apsw',
    'dask': "dask (fleets): pip install 'fayet_ros[fleet]'",
    'distributed': "dask.distributed (fleets): pip install 'fayet_ros[fleet]'",
    'pyarrow': "pyarrow (for --out FILE.parquet): pip install 'fayet_ros[fleet]'",
    'tqdm': "tqdm (the progress bar): pip install 'fayet_ros[fleet]'",
}
ROS_MODULES = {
    'rclpy',
    'rpyutils',
    'builtin_interfaces',
    'geometry_msgs',
    'std_msgs',
    'sensor_msgs',
    'trajectory_msgs',
    'visualization_msgs',
    'diagnostic_msgs',
    'std_srvs',
    'rcl_interfaces',
    'rosgraph_msgs',
    'ament_index_python',
    'launch',
    'launch_ros',
}


def missing_dependency(err: ImportError) -> str | None:
    """What to install for this import error, or None when it is not a missing dependency
    that this package names (a bug: let it raise)."""
    name = (err.name or '').split('.')[0]
    if name in ROS_MODULES or name.startswith(('rcl', 'rosidl', 'rmw')) or 'librmw' in str(err):
        return ROS_HINT
    if isinstance(err, ModuleNotFoundError):
        return HINTS.get(name)
    return None


def one_line(err: BaseException) -> str:
    """An exception's message on one line (its type's name when it has none)."""
    return ' '.join(str(err).split()) or type(err).__name__
