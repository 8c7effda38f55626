"""``pip install .`` alone, in a fresh virtual environment without ROS, matplotlib, trimesh
or dask: every console script either runs or says in one line what to install."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import pytest
from support import BAGS

REPO = Path(__file__).resolve().parents[1]
START = ('0', '-1.7', '1.6', '-1.5', '-1.4', '0')  # the bundled arm recording's
# minutes of downloads and builds: its own step (make test-install), not part of make test
pytestmark = pytest.mark.install


@pytest.fixture(scope='module')
def bare_venv(tmp_path_factory):
    venv = tmp_path_factory.mktemp('bare') / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', str(venv)], check=True)
    pip = subprocess.run(
        [
            str(venv / 'bin' / 'pip'),
            'install',
            '--quiet',
            '--disable-pip-version-check',
            str(REPO),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert pip.returncode == 0, pip.stderr[-2000:]
    return venv / 'bin'


def _run(bin_dir: Path, *argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV')}
    env['PATH'] = f'{bin_dir}{os.pathsep}{env.get("PATH", "")}'
    return subprocess.run(
        [str(bin_dir / argv[0]), *argv[1:]],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


def test_the_bare_install_has_no_ros_and_no_plotting(bare_venv, tmp_path):
    # the premise of the other tests: what they say is missing is missing
    probe = _run(
        bare_venv, 'python', '-c', 'import importlib.util as u; '
        "print([m for m in ('rclpy', 'matplotlib', 'trimesh', 'dask', 'distributed', 'pyarrow')"
        ' if u.find_spec(m)])',
        cwd=tmp_path,
    )  # fmt: skip
    assert probe.stdout.strip() == '[]', probe.stdout + probe.stderr


@pytest.mark.parametrize(
    'argv',
    [
        ('fayet_identify', '{bags}/payload_noisy', '--json'),
        ('fayet_identify', '{bags}/payload_world_noisy', '--wrench-frame', 'world', '--json'),
        ('fayet_identify', '{bags}/arm_noisy', '--joint-states', '/joint_states', '--json'),
        ('fayet_identify', '{bags}/payload_noisy', '--format', 'yaml'),
        ('fayet_simulate', 'out', '--duration', '2'),
        (
            'fayet_excite',
            '--robot-description',
            '{bags}/arm_noisy',
            '--body-frame',
            'ft_sensor',
            '--start',
            *START,
            '--duration',
            '2',
            '--out',
            'm.csv',
            '--json',
        ),  # fmt: skip
    ],
)
def test_the_offline_scripts_run(bare_venv, tmp_path, argv):
    proc = _run(bare_venv, *(a.format(bags=BAGS) for a in argv), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.parametrize(
    ('argv', 'install'),
    [
        (('fayet_node',), 'fayet_ros[ros]'),
        (('fayet_play', '{bags}/payload_noisy'), 'fayet_ros[ros]'),
        (('python', '-m', 'fayet_ros.ros.demo', '{bags}/payload_noisy'), 'fayet_ros[ros]'),
        (('fayet_identify', '{bags}/payload_noisy', '--plot', 'x.png'), 'fayet_ros[plot]'),
        (('fayet_identify', '{bags}/payload_noisy', '--prior', 'tool.stl'), 'fayet_ros[shapes]'),
        (('fayet_fleet', '{bags}/payload_noisy'), 'fayet_ros[fleet]'),
        (('fayet_fleet', '{bags}/payload_noisy', '--out', 'x.parquet'), 'fayet_ros[fleet]'),
        (
            (
                'fayet_excite',
                '--robot-description',
                '{bags}/arm_noisy',
                '--body-frame',
                'ft_sensor',
                '--start',
                *START,
                '--duration',
                '2',
                '--publish',
                '/x',
                '--yes',
            ),
            'fayet_ros[ros]',
        ),
    ],
)
def test_a_missing_extra_is_one_line(bare_venv, tmp_path, argv, install):
    (tmp_path / 'tool.stl').write_text('solid tool\nendsolid tool\n')
    proc = _run(bare_venv, *(a.format(bags=BAGS) for a in argv), cwd=tmp_path)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('error: ') and f"pip install '{install}'" in lines[0]
    assert not (tmp_path / 'x.png').exists()
