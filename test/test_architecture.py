"""Layering: the numeric core imports neither ROS nor rosbags, and the offline path stays lean."""

from __future__ import annotations

import subprocess
import sys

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
