"""What real F/T calibrations look like: a few static poses (the ft_calib use case) and short
recordings."""

from __future__ import annotations

import numpy as np
import pytest
from support import BIAS, errors, estimate, payload_body, preprocess, recording_of, static_poses

from fayet_ros import sim


@pytest.mark.parametrize('seed', [3, 4])
def test_static_poses_give_mass_com_and_offset_not_inertia(seed):
    rec = static_poses(seed)
    est = estimate(preprocess(rec), bias=True)
    e, u = errors(est.parameters, rec.truth), est.uncertainty()
    assert e['mass'] <= 2e-3 and e['com'] <= 1e-3, e
    assert est.bias is not None
    np.testing.assert_allclose(est.bias[0], BIAS.bias_force, rtol=0, atol=0.05)
    np.testing.assert_allclose(est.bias[1], BIAS.bias_torque, rtol=0, atol=0.005)
    # the inertia is reported as what it is: not identified (not a number to load)
    assert u.identified['mass'] and u.identified['com'] and not u.identified['inertia']


def _vector(p):
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


@pytest.mark.slow
@pytest.mark.parametrize('bias', [False, True], ids=['H', 'H+bias'])
def test_ten_seconds_get_honest_standard_deviations(bias):
    # blocks of 0.25 s (36 in 10 s) instead of 1 s: the covariance rests on them
    body = payload_body()
    truth = _vector(body)
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(0))
    inside = []
    for draw in range(40):
        rec = recording_of(motion, duration=10.0, seed=2000 + draw, wrench_offset=0.00037)
        est = estimate(preprocess(rec), bias=bias)
        u = est.uncertainty()
        assert u.known and u.identified['mass'] and u.identified['com'], draw
        std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[np.triu_indices(3)]])
        inside.append(np.abs(_vector(est.parameters) - truth) <= 2 * std)
    # README: 94.8 % (H) and 98.0 % (H + bias) of the ten true parameters within ±2σ
    assert 0.90 <= np.mean(inside) <= 0.99, np.mean(inside)
