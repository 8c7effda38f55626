"""Physically consistent estimates: light, slender tools under F/T noise."""

from __future__ import annotations

import numpy as np
import pytest
from support import estimate, preprocess, sums_of

from fayet_ros import sim
from fayet_ros.core.barrier import consistent_solve
from fayet_ros.core.inertia import check_consistency
from fayet_ros.core.layout import INERTIAL
from fayet_ros.core.uncertainty import weighted_normal_equations

FT_NOISE = sim.Noise(position=1e-4, orientation=1e-3, force=0.05, torque=0.002)
IU = np.triu_indices(3)


def _vector(p):
    return np.concatenate([[p.mass], p.com, p.inertia[IU]])


def _samples(body, seed, duration=20.0):
    rec = sim.payload_experiment(
        duration=duration,
        gravity=[0, 0, -9.81],
        noise=FT_NOISE,
        rng=np.random.default_rng(seed),
        body=body,
    )
    return preprocess(rec)


@pytest.mark.parametrize(
    ('name', 'body'),
    [('tool 10 g', sim.light_tool_body()), ('file 20 g', sim.needle_file_body())],
)
def test_light_slender_tools_are_consistent(name, body):
    # what the constraint may claim: H > 0 always; and since min J s.t. H > 0 is the
    # projection of the least-squares H onto a convex set that holds the truth, in the metric
    # of J (its normal matrix N), it is never farther from the truth than the least-squares H
    # is (a projection onto a convex set is non-expansive). The errors stay within 4 of their
    # standard deviations. (The errors themselves are a figure of make bench,
    # bench/bench_core.py.)
    truth = body.pseudo_inertia
    unconstrained_inconsistent = 0
    for seed in range(1, 6):
        est = estimate(_samples(body, seed))
        H_u = est.result.H
        assert check_consistency(est.H).consistent, (name, seed)
        unconstrained_inconsistent += not check_consistency(H_u).consistent
        N, _ = weighted_normal_equations(est.sums, est.force_weight, INERTIAL)
        d_c, d_u = (INERTIAL.pack(H - truth) for H in (est.H, H_u))
        assert d_c @ N @ d_c <= (d_u @ N @ d_u) * (1 + 1e-9), (name, seed)
        u = est.uncertainty()
        std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[IU]])
        z = (_vector(est.parameters) - _vector(body)) / std
        assert np.abs(z).max() <= 4.0, (name, seed, z)
    assert unconstrained_inconsistent >= 1


def test_constrained_solution_satisfies_kkt():
    # min J s.t. H >= 0: grad J(H*) = Z >= 0, <Z, H*> = 0 (the barrier's limit)
    samples = _samples(sim.light_tool_body(), seed=2)
    sums = sums_of(samples)
    res = consistent_solve(sums)
    assert res.active and check_consistency(res.H).positive_definite
    assert not check_consistency(res.H_unconstrained).positive_definite
    Z = sums.gradient(res.H)
    scale = np.abs(sums.B).max()
    assert np.linalg.eigvalsh(Z).min() > -1e-6 * scale
    assert abs(np.sum(Z * res.H)) < 1e-6 * scale * np.abs(res.H).max()
    assert sums.J(res.H) >= sums.J(res.H_unconstrained)


def test_consistent_input_is_left_alone(noisy_recording):
    sums = sums_of(preprocess(noisy_recording))
    res = consistent_solve(sums)
    assert not res.active and res.distance == 0.0
    np.testing.assert_array_equal(res.H, res.H_unconstrained)
