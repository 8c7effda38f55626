"""Honest standard deviations, and the excitation report."""

from __future__ import annotations

import numpy as np
import pytest
from support import GRAVITY, NOISY, estimate, preprocess, recording_of, sums_of

from fayet_ros import sim
from fayet_ros.core import solvers
from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.core.layout import INERTIAL, WITH_BIAS, unvech
from fayet_ros.core.sums import FayetSums
from fayet_ros.core.uncertainty import derived_jacobian


def _identify(rec, **settings):
    return estimate(preprocess(rec), **settings)


def _vector(p):
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


def derived(x):
    return _vector(InertialParameters.from_pseudo_inertia(unvech(x[:10])))


def test_the_derived_jacobian_is_the_central_differences_point_by_point():
    # the (10, n) Jacobian from two batched evaluations against the ten pairs of single ones
    # of InertialParameters.from_pseudo_inertia: the same numbers, to the last bit
    rng = np.random.default_rng(7)
    for layout in (INERTIAL, WITH_BIAS):
        for _ in range(30):
            Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
            rotation = Q * np.sign(np.diag(R))
            rotation *= np.linalg.det(rotation)  # a rotation, det +1
            body = box(
                rng.uniform(0.01, 5.0), rng.uniform(0.005, 0.5, 3),
                center=rng.normal(0.0, 0.1, 3), rotation=rotation,
            )  # fmt: skip
            x = layout.pack(body.pseudo_inertia)
            if layout.bias:
                x[10:] = rng.normal(size=layout.n - 10)
            xh = x[:10]
            h = 1e-7 * np.maximum(np.abs(xh), np.abs(xh).max() * 1e-6)
            reference = np.zeros((10, layout.n))
            for i in range(10):
                e = np.zeros(layout.n)
                e[i] = h[i]
                reference[:, i] = (derived(x + e) - derived(x - e)) / (2 * h[i])
            assert np.array_equal(derived_jacobian(x), reference)


@pytest.mark.slow
def test_two_sigma_coverage_over_50_noise_draws():
    body = sim.payload_body()
    truth = _vector(body)
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(0))
    inside = []
    for draw in range(50):
        rec = recording_of(motion, duration=30.0, seed=1000 + draw, wrench_offset=0.00037)
        est = _identify(rec)
        u = est.uncertainty()
        std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[np.triu_indices(3)]])
        inside.append(np.abs(_vector(est.parameters) - truth) <= 2 * std)
    inside = np.array(inside)
    # README: 97.2 % of the ten true parameters within ±2σ over these 50 draws
    assert 0.90 <= inside.mean() <= 0.99, f'{inside.mean():.3f} inside ±2σ'


# ---------------------------------------------------------------------------- Fisher oracle
# A known case: the payload under the robot excitation, the pose exact, the wrench with the
# simulator's noise (white, Gaussian, SIGMA_FORCE and SIGMA_TORQUE per component at each
# wrench sample). Its Fisher information is built apart from the estimator: the Jacobian of
# the Newton–Euler wrench (sim.inverse_dynamics) in the reported parameters
# (m, c, upper triangle of I_G) by central differences, weighted by the inverse noise
# variances. 300 s: about 300 blocks, so that the reported standard deviations, themselves
# estimates from the data, are within a few percent of their expectation.
SIGMA_FORCE, SIGMA_TORQUE = 0.2, 0.01
FISHER_SECONDS, FISHER_POSE_RATE, FISHER_WRENCH_RATE = 300.0, 125.0, 250.0
IU = np.triu_indices(3)


def _parameters(v):
    inertia = np.zeros((3, 3))
    inertia[IU] = v[4:]
    return InertialParameters(v[0], v[1:4], inertia + np.triu(inertia, 1).T)


@pytest.fixture(scope='module')
def fisher_case():
    body = sim.payload_body()
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(0))
    rec = sim.record(
        body, motion.sample, duration=FISHER_SECONDS, pose_rate=FISHER_POSE_RATE,
        wrench_rate=FISHER_WRENCH_RATE, gravity=GRAVITY,
        noise=sim.Noise(force=SIGMA_FORCE, torque=SIGMA_TORQUE),
        rng=np.random.default_rng(7),
    )  # fmt: skip
    # the wrench samples' motion, as the simulator sampled it
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) / 1e9
    samples = motion.sample(t)
    v0 = _vector(body)
    columns = []  # d wrench / d parameter: (force, torque) of every sample, per parameter
    for i in range(10):
        h = 1e-6 * max(abs(v0[i]), 1e-3)
        step = np.zeros(10)
        step[i] = h
        up = sim.inverse_dynamics(_parameters(v0 + step), samples, GRAVITY)
        down = sim.inverse_dynamics(_parameters(v0 - step), samples, GRAVITY)
        columns.append([(a - b) / (2 * h) for a, b in zip(up, down, strict=True)])
    A_force = np.stack([c[0].ravel() for c in columns], axis=1)
    A_torque = np.stack([c[1].ravel() for c in columns], axis=1)
    return body, estimate(preprocess(rec)), A_force.T @ A_force, A_torque.T @ A_torque


def _weighted_covariance(force_normal, torque_normal, s):
    """Covariance of least squares with the force residual weighted by s (m) against the
    torque residual, under the case's noise: (A^T W A)^-1 A^T W Σ W A (A^T W A)^-1."""
    N = torque_normal + s**2 * force_normal
    meat = SIGMA_TORQUE**2 * torque_normal + s**4 * SIGMA_FORCE**2 * force_normal
    Ni = np.linalg.inv(N)
    return Ni @ meat @ Ni


@pytest.mark.slow
def test_standard_deviations_are_the_inverse_fisher_information(fisher_case):
    body, est, force_normal, torque_normal = fisher_case
    # the Cramér–Rao bound of the case: the inverse of its Fisher information
    fisher = force_normal / SIGMA_FORCE**2 + torque_normal / SIGMA_TORQUE**2
    crb = np.sqrt(np.diag(np.linalg.inv(fisher)))
    u = est.uncertainty()
    std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[IU]])
    ratio = std / crb
    # each within the spread of a 300-block estimate, and no common factor off
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    assert abs(np.mean(np.log(ratio))) < 0.06, ratio
    # (the estimate is efficient: least squares with the weight of least variance, below)
    assert np.all(np.abs(_vector(est.parameters) - _vector(body)) <= 4 * crb)


@pytest.mark.slow
def test_the_force_weight_is_the_one_of_least_variance(fisher_case):
    _, est, force_normal, torque_normal = fisher_case
    # brute force: the covariance of the weighted least squares over a fine grid of weights;
    # every variance is least at the same weight (Gauss–Markov), the one the estimator must
    # find from the residuals
    grid = np.geomspace(1e-3, 1.0, 601)  # 1.2 % steps
    crb = np.diag(np.linalg.inv(force_normal / SIGMA_FORCE**2 + torque_normal / SIGMA_TORQUE**2))
    cost = [np.sum(np.diag(_weighted_covariance(force_normal, torque_normal, s)) / crb)
            for s in grid]  # fmt: skip
    best = float(grid[int(np.argmin(cost))])
    assert abs(np.log(est.force_weight / best)) <= 0.03, (est.force_weight, best)


def test_weighted_sums_equal_sums_of_weighted_samples(noisy_recording):
    s = preprocess(noisy_recording)
    s = type(s)(s.Psi[:2000], s.Gamma[:2000], s.weights[:2000], s.stamps[:2000])
    sums = sums_of(s)
    w = 0.05
    S, Si = np.diag([1, 1, 1, w]), np.diag([1, 1, 1, 1 / w])
    direct = FayetSums()
    direct.add(S @ s.Psi @ Si, S @ s.Gamma @ S, s.weights)
    derived = sums.weighted(w)
    for name in ('P', 'Q', 'X', 'C', 'G'):
        a, b = getattr(derived, name), getattr(direct, name)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    assert derived.c == pytest.approx(direct.c, rel=1e-12)
    H = solvers.solve(sums).H
    J_t, J_f = sums.J_parts(H)
    # J cancels down from c: compare to rounding of c
    assert J_t + J_f == pytest.approx(sums.J(H), abs=1e-12 * sums.c)
    assert direct.J(S @ H @ S) == pytest.approx(J_t + w * w * J_f, abs=1e-12 * sums.c)


def test_slow_motion_leaves_inertia_unidentified():
    # a slow, gravity-dominated motion: orientation changes, but hardly any angular
    # acceleration, so the torque is m c x g alone and the inertia is not excited
    slow = sim.SumOfSines.robot_excitation(
        np.random.default_rng(4), base_frequency=0.004, position_amplitude=0.01
    )
    rec = recording_of(slow, duration=30.0, seed=5)
    u = _identify(rec).uncertainty()
    assert u.identified['mass'] and u.identified['com']
    assert not u.identified['inertia']
    # the same body under the normal excitation: everything identified
    fast = sim.payload_experiment(gravity=[0, 0, -9.81], noise=NOISY, rng=np.random.default_rng(5))
    u_fast = _identify(fast).uncertainty()
    assert all(u_fast.identified.values())


def test_rotation_about_one_axis_names_the_unexcited_directions():
    m = sim.SumOfSines.robot_excitation(np.random.default_rng(4))
    yaw_only = sim.SumOfSines(
        m.position_amplitudes,
        m.position_frequencies,
        m.position_phases,
        m.angle_amplitudes * np.array([[1.0], [0.0], [0.0]]),
        m.angle_frequencies,
        m.angle_phases,
    )
    rec = recording_of(yaw_only, duration=30.0, seed=5)
    u = _identify(rec).uncertainty()
    assert u.condition > 1e4 and u.unexcited
    assert any('K_' in text for text in u.unexcited)
    assert not u.identified['inertia']


def test_scores_in_batches_equal_scores_block_by_block(noisy_recording, monkeypatch):
    # the block scores are computed 64 blocks at a time; one at a time gives the same sums
    from fayet_ros.core import uncertainty
    from fayet_ros.core.layout import INERTIAL, WITH_BIAS

    s = preprocess(noisy_recording)
    for layout in (INERTIAL, WITH_BIAS):
        batched = estimate(s, bias=layout.bias).scores
        batched.flush()
        monkeypatch.setattr(uncertainty, '_BATCH', 1)
        single = estimate(s, bias=layout.bias).scores
        monkeypatch.undo()
        assert single.blocks == batched.blocks >= 29
        for name in ('Y0', 'Y1', 'last'):
            a, b = getattr(batched, name), getattr(single, name)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=name)


def _score_vector(block: FayetSums, layout) -> np.ndarray:  # noqa: ANN001
    """A block's score vector by the 4x4 sums' normal equations at force weights 1 and 2."""
    from fayet_ros.core.sums import normal_equations_of, rhs_of

    arrays = [getattr(block, k)[None] for k in 'PQXCG']
    N1, b1 = normal_equations_of(*arrays, np.array([block.duration]), layout, 1.0)
    N2, b2 = normal_equations_of(*arrays, np.array([block.duration]), layout, 2.0)
    d1, d2 = (rhs_of(block.Xd[None], block.Gd[None], layout, s) for s in (1.0, 2.0))
    N_F, b_F, d_F = (N2 - N1) / 3.0, (b2 - b1) / 3.0, (d2 - d1) / 3.0
    return np.concatenate([(N1 - N_F).ravel(), N_F.ravel(), (b1 - b_F)[0], b_F[0],
                           (d1 - d_F)[0], d_F[0]])  # fmt: skip


def test_scores_by_their_linear_maps_equal_the_normal_equations_of_each_block():
    # flush takes each block's score vector as fixed linear maps of its sums; the reference
    # is the normal equations of the block's 4x4 sums (weights 1 and 2), block by block
    from fayet_ros.core.layout import INERTIAL, WITH_BIAS
    from fayet_ros.core.uncertainty import ScoreSums

    rng = np.random.default_rng(3)
    blocks = []
    for _ in range(70):  # more than one batch
        n = int(rng.integers(5, 40))
        Psi = rng.normal(size=(n, 4, 4))
        Psi[:, 3] = 0.0
        Gamma = rng.normal(size=(n, 4, 4))
        block = FayetSums()
        block.add(Psi, Gamma - np.swapaxes(Gamma, 1, 2), rng.uniform(1e-3, 2e-3, n),
                  rng.normal(size=(n, 4, 4)))  # fmt: skip
        blocks.append(block)
    for layout in (INERTIAL, WITH_BIAS):
        scores = ScoreSums(layout)
        for block in blocks:
            scores.close_block(block)
        scores.flush()
        Y = np.stack([_score_vector(b, layout) for b in blocks])
        Y0, Y1 = Y.T @ Y, Y[1:].T @ Y[:-1]
        for a, b, name in (
            (scores.Y0, Y0, 'Y0'),
            (scores.Y1, Y1, 'Y1'),
            (scores.last, Y[-1], 'last'),
        ):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max(), err_msg=name)
        # N_T and N_F symmetric, as the normal matrices are
        n = layout.n
        for part in (slice(0, n * n), slice(n * n, 2 * n * n)):
            N = scores.last[part].reshape(n, n)
            assert np.array_equal(N, N.T)


def test_the_normal_map_is_normal_equations_of_unit_sums():
    # the derivatives of N by the sums, term by term, equal N of each unit input exactly
    from fayet_ros.core.layout import INERTIAL, WITH_BIAS
    from fayet_ros.core.sums import normal_equations_of
    from fayet_ros.core.uncertainty import _normal_map

    unit, zero = np.eye(289), np.zeros((289, 4, 4))
    P, Q, C = (unit[:, a:b].reshape(289, w, w) for a, b, w in ((0, 16, 4), (16, 272, 16),
                                                               (272, 288, 4)))  # fmt: skip
    for layout in (INERTIAL, WITH_BIAS):
        for s in (1.0, 2.0, 0.3):
            N = normal_equations_of(P, Q, zero, C, zero, unit[:, 288], layout, s)[0]
            np.testing.assert_allclose(_normal_map(layout, s), N, rtol=1e-15, atol=0)
