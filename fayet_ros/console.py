"""The console scripts' entry points: each adapter imported only when its script runs, and a
dependency that is not installed said in one line, not as a traceback; so is an input too
large for the memory here.

``pip install .`` installs what ``fayet_identify``, ``fayet_simulate`` and ``fayet_excite``
need; matplotlib (``--plot``), trimesh (``--shape``, mesh priors), ROS 2 (``fayet_node``,
``fayet_play``, ``fayet_excite --publish``) and dask, pyarrow, tqdm (``fayet_fleet``) are
extras. The adapters import ROS at module level
(rclpy's message classes are needed to define the node), so the guard has to sit outside
them, here.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import os
import sys

from fayet_ros.errors import missing_dependency

__all__ = ['identify', 'simulate', 'play', 'node', 'fleet', 'excite']


# The linear algebra is small and dense (4x4 matrices, normal equations of 10 to 17 unknowns):
# BLAS threads only add overhead, and on a busy machine they stall small products. Set before
# numpy loads, in the scripts only: a program that imports the library keeps its own choice.
THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def single_threaded_blas() -> None:
    """One BLAS thread unless the user's environment says otherwise."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, '1')


def _run(prog: str, module: str, function: str) -> int:
    single_threaded_blas()
    try:
        main: Callable[[], int] = getattr(importlib.import_module(module), function)
        return main()
    except ImportError as err:
        hint = missing_dependency(err)
        if hint is None:
            raise
        print(f'error: {prog} needs {hint}', file=sys.stderr)
        return 1
    except MemoryError as err:  # whatever input the script read was too large for this machine
        detail = ' '.join(str(err).split()) or 'no detail'
        print(f'error: {prog}: out of memory ({detail})', file=sys.stderr)
        return 1


def identify() -> int:
    return _run('fayet_identify', 'fayet_ros.cli.identify', 'identify_main')


def simulate() -> int:
    return _run('fayet_simulate', 'fayet_ros.cli.simulate', 'simulate_main')


def play() -> int:
    return _run('fayet_play', 'fayet_ros.ros.play', 'main')


def node() -> int:
    return _run('fayet_node', 'fayet_ros.ros.node', 'main')


def fleet() -> int:
    return _run('fayet_fleet', 'fayet_ros.cli.fleet', 'main')


def excite() -> int:
    return _run('fayet_excite', 'fayet_ros.cli.excite', 'main')
