"""Layering: the numeric core imports neither ROS nor rosbags, and the offline path stays lean."""

from __future__ import annotations

import subprocess
import sys

from conftest import BAGS
import pytest

CORE = [
    'inertia', 'fayet', 'estimator', 'kinematics', 'simulate', 'consistency', 'uncertainty',
    'cdr',
]


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, '-c', f'{code}\nimport sys\nprint(" ".join(sorted(sys.modules)))'],
        capture_output=True, text=True, check=True,
    )
    return set(out.stdout.split())


@pytest.mark.parametrize('name', CORE)
def test_core_module_imports_no_ros(name):
    mods = _modules_after(f'import fayet_ros.{name}')
    assert not {m for m in mods if m.split('.')[0] in ('rclpy', 'rosbags', 'geometry_msgs')}


def test_offline_path_does_not_import_scipy():
    # scipy.signal alone costs 1.4 s of start-up here, longer than a whole offline run
    mods = _modules_after('import fayet_ros.cli, fayet_ros.kinematics, fayet_ros.estimator')
    assert not {m for m in mods if m.split('.')[0] in ('scipy', 'rclpy', 'matplotlib')}


def test_an_offline_run_stays_lean():
    # numpy.ma (imported by the first numpy.median/unique call, 13 ms) and scipy stay out
    code = (
        'import contextlib, io\n'
        'from fayet_ros.cli import identify_main\n'
        'with contextlib.redirect_stdout(io.StringIO()):\n'
        f'    assert identify_main([{str(BAGS / "payload_noisy")!r}, "--json"]) == 0'
    )
    mods = _modules_after(code)
    assert not {m for m in mods if m.split('.')[0] in ('scipy', 'rclpy', 'matplotlib')}
    assert 'numpy.ma' not in mods
