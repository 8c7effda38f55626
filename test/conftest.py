"""The environment of the test run (DDS on localhost only, one fixed domain) and the shared
fixtures; the helpers are in support.py."""

from __future__ import annotations

import os

# Before anything imports rclpy: no multicast on the network interface, one fixed domain;
# under pytest-xdist each worker gets a domain of its own (the base + the worker's number), so
# that the DDS tests of two workers never see each other's nodes.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
_WORKER = os.environ.get('PYTEST_XDIST_WORKER', '')  # 'gw0', 'gw1', ... (unset: no xdist)
if _WORKER.startswith('gw'):
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['ROS_DOMAIN_ID']) + int(_WORKER[2:]))
# one BLAS thread, as the console scripts set it (two workers on two cores)
for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')

import pytest  # noqa: E402
from support import (  # noqa: E402, F401 - re-exported for the tests that import them here
    BAGS,
    GRAVITY,
    NOISY,
    errors,
    payload_body,
    payload_recording,
    run_cli,
)

from fayet_ros import sim  # noqa: E402


@pytest.fixture(scope='session')
def clean_recording() -> sim.Recording:
    return payload_recording()


@pytest.fixture(scope='session')
def noisy_recording() -> sim.Recording:
    return payload_recording(noise=NOISY)
