"""Honest standard deviations, and the excitation report."""

from __future__ import annotations

from conftest import NOISY
import numpy as np
import pytest

from fayet_ros import estimator, simulate
from fayet_ros.kinematics import Preprocessor


def _identify(rec, **settings):
    pre = Preprocessor()
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    s = pre.finish()
    est = estimator.Estimator(estimator.EstimatorSettings(**settings))
    est.update(s.Psi, s.Gamma, s.weights)
    est.solve()
    return est


def _vector(p):
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


def test_two_sigma_coverage_over_50_noise_draws():
    body = simulate.payload_body()
    truth = _vector(body)
    motion = simulate.SumOfSines.robot_excitation(np.random.default_rng(0))
    inside = []
    for draw in range(50):
        rec = simulate.record(body, motion.sample, duration=30.0, pose_rate=200.0,
                              wrench_rate=1000.0, gravity=[0, 0, -9.81], wrench_offset=0.00037,
                              noise=NOISY, rng=np.random.default_rng(1000 + draw))
        est = _identify(rec)
        u = est.uncertainty()
        std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[np.triu_indices(3)]])
        inside.append(np.abs(_vector(est.parameters) - truth) <= 2 * std)
    inside = np.array(inside)
    print(f'fraction of the 10 true parameters inside ±2σ over 50 draws: {inside.mean():.3f} '
          f'(per parameter {np.round(inside.mean(0), 2)})')
    assert 0.90 <= inside.mean() <= 0.99


def test_weighted_sums_equal_sums_of_weighted_samples(noisy_recording):
    pre = Preprocessor()
    rec = noisy_recording
    pre.push_poses(rec.pose_stamps[:2000], rec.positions[:2000], rec.quaternions[:2000])
    pre.push_wrenches(rec.wrench_stamps[:10000], rec.forces[:10000], rec.torques[:10000])
    s = pre.finish()
    sums = estimator.FayetSums()
    sums.add(s.Psi, s.Gamma, s.weights)
    w = 0.05
    S, Si = np.diag([1, 1, 1, w]), np.diag([1, 1, 1, 1 / w])
    direct = estimator.FayetSums()
    direct.add(S @ s.Psi @ Si, S @ s.Gamma @ S, s.weights)
    derived = sums.weighted(w)
    for name in ('P', 'Q', 'X'):
        a, b = getattr(derived, name), getattr(direct, name)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    assert derived.c == pytest.approx(direct.c, rel=1e-12)
    H = estimator.conjugate_gradient(sums).H
    J_t, J_f = sums.J_parts(H)
    # J cancels down from c: compare to rounding of c
    assert J_t + J_f == pytest.approx(sums.J(H), abs=1e-12 * sums.c)
    assert direct.J(S @ H @ S) == pytest.approx(J_t + w * w * J_f, abs=1e-12 * sums.c)


def test_slow_motion_leaves_inertia_unidentified():
    # a slow, gravity-dominated motion: orientation changes, but hardly any angular
    # acceleration, so the torque is m c x g alone and the inertia is not excited
    body = simulate.payload_body()
    slow = simulate.SumOfSines.robot_excitation(np.random.default_rng(4), base_frequency=0.004,
                                                position_amplitude=0.01)
    rec = simulate.record(body, slow.sample, duration=30.0, pose_rate=200.0, wrench_rate=1000.0,
                          gravity=[0, 0, -9.81], noise=NOISY, rng=np.random.default_rng(5))
    u = _identify(rec).uncertainty()
    print('slow motion:', u.identified, f'condition {u.condition:.3g}', u.unexcited)
    assert u.identified['mass'] and u.identified['com']
    assert not u.identified['inertia']
    # the same body under the normal excitation: everything identified
    fast = simulate.payload_experiment(gravity=[0, 0, -9.81], noise=NOISY,
                                       rng=np.random.default_rng(5))
    u_fast = _identify(fast).uncertainty()
    print('excited:', u_fast.identified, f'condition {u_fast.condition:.3g}')
    assert all(u_fast.identified.values())


def test_rotation_about_one_axis_names_the_unexcited_directions():
    body = simulate.payload_body()
    m = simulate.SumOfSines.robot_excitation(np.random.default_rng(4))
    yaw_only = simulate.SumOfSines(
        m.position_amplitudes, m.position_frequencies, m.position_phases,
        m.angle_amplitudes * np.array([[1.0], [0.0], [0.0]]), m.angle_frequencies,
        m.angle_phases,
    )
    rec = simulate.record(body, yaw_only.sample, duration=30.0, pose_rate=200.0,
                          wrench_rate=1000.0, gravity=[0, 0, -9.81], noise=NOISY,
                          rng=np.random.default_rng(5))
    u = _identify(rec).uncertainty()
    print('yaw only:', u.identified, f'condition {u.condition:.3g}', u.unexcited)
    assert u.condition > 1e4 and u.unexcited
    assert any('K_' in text for text in u.unexcited)
    assert not u.identified['inertia']
