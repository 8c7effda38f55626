"""Shared test set-up: DDS on localhost only, a fixed domain, and simulated recordings."""

from __future__ import annotations

import os

# Before anything imports rclpy: no multicast on the network interface, one fixed domain.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fayet_ros import inertia, simulate  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])


payload_body = simulate.payload_body


def payload_recording(
    *, seed: int = 1, duration: float = 30.0, noise: simulate.Noise = simulate.Noise(),
    wrench_frame: str = 'body',
) -> simulate.Recording:
    return simulate.payload_experiment(
        duration=duration, gravity=GRAVITY, wrench_frame=wrench_frame, noise=noise,
        rng=np.random.default_rng(seed),
    )


NOISY = simulate.Noise(position=1e-4, orientation=1e-3, force=0.2, torque=0.01)


@pytest.fixture(scope='session')
def clean_recording() -> simulate.Recording:
    return payload_recording()


@pytest.fixture(scope='session')
def noisy_recording() -> simulate.Recording:
    return payload_recording(noise=NOISY)


def errors(est: inertia.InertialParameters, truth: inertia.InertialParameters) -> dict:
    """Mass [relative], COM [m], inertia [Frobenius relative] errors."""
    return {
        'mass': abs(est.mass - truth.mass) / truth.mass,
        'com': float(np.linalg.norm(est.com - truth.com)),
        'inertia': float(
            np.linalg.norm(est.inertia - truth.inertia) / np.linalg.norm(truth.inertia)
        ),
    }


REPO = __import__('pathlib').Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'


def run_cli(name: str, *args: str, timeout: float = 120.0):
    """Run a console script as a user would (the installed entry point when there is one)."""
    import shutil
    import subprocess
    import sys

    script = shutil.which(name, path=str(__import__('pathlib').Path(sys.executable).parent))
    entry = {
        'fayet_identify': 'fayet_ros.cli:identify_main',
        'fayet_simulate': 'fayet_ros.cli:simulate_main',
        'fayet_play': 'fayet_ros.play:main',
        'fayet_node': 'fayet_ros.node:main',
    }[name]
    if script:
        cmd = [script, *args]
    else:
        module, func = entry.split(':')
        cmd = [sys.executable, '-c',
               f'import sys; from {module} import {func}; sys.exit({func}(sys.argv[1:]))', *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO)
