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
from fayet_ros.kinematics import rotation_vector_to_matrix  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])


def payload_body() -> inertia.InertialParameters:
    """A tool on a flange: a tilted aluminium block and an adapter cylinder (2 kg)."""
    block = inertia.box(
        1.5,
        [0.1, 0.08, 0.06],
        center=[0.01, -0.02, 0.07],
        rotation=rotation_vector_to_matrix([0.2, 0.3, -0.1]),
    )
    flange = inertia.cylinder(0.5, 0.04, 0.03, center=[0.0, 0.0, 0.015])
    return inertia.composite(block, flange)


def payload_recording(
    *, seed: int = 1, duration: float = 30.0, noise: simulate.Noise = simulate.Noise(),
    wrench_frame: str = 'body',
) -> simulate.Recording:
    rng = np.random.default_rng(seed)
    motion = simulate.SumOfSines.robot_excitation(rng)
    return simulate.record(
        payload_body(),
        motion.sample,
        duration=duration,
        pose_rate=200.0,
        wrench_rate=1000.0,
        gravity=GRAVITY,
        wrench_frame=wrench_frame,
        wrench_offset=0.00037,
        noise=noise,
        rng=rng,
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
