"""Physically consistent estimates: light, slender tools under F/T noise."""

from __future__ import annotations

from conftest import errors
import numpy as np
import pytest

from fayet_ros import estimator, simulate
from fayet_ros.consistency import consistent_solve
from fayet_ros.inertia import InertialParameters, check_consistency
from fayet_ros.kinematics import Preprocessor

FT_NOISE = simulate.Noise(position=1e-4, orientation=1e-3, force=0.05, torque=0.002)


def _samples(body, seed, duration=20.0):
    rec = simulate.payload_experiment(duration=duration, gravity=[0, 0, -9.81], noise=FT_NOISE,
                                      rng=np.random.default_rng(seed), body=body)
    pre = Preprocessor()
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    return pre.finish()


def _estimate(samples, **settings):
    est = estimator.Estimator(estimator.EstimatorSettings(**settings))
    est.update(samples.Psi, samples.Gamma, samples.weights)
    est.solve()
    return est


@pytest.mark.parametrize(('name', 'body'), [('tool 10 g', simulate.light_tool_body()),
                                            ('file 20 g', simulate.needle_file_body())])
def test_light_slender_tools_are_consistent(name, body):
    worst, unconstrained_inconsistent = 0.0, 0
    for seed in range(1, 6):
        est = _estimate(_samples(body, seed))
        H_u = est.result.H
        assert check_consistency(est.H).consistent, (name, seed)
        err = errors(est.parameters, body)
        err_u = (errors(InertialParameters.from_pseudo_inertia(H_u), body)['inertia']
                 if H_u[3, 3] > 0 else float('nan'))
        unconstrained_inconsistent += not check_consistency(H_u).consistent
        print(f'{name} seed {seed}: inertia error {100 * err["inertia"]:.2f} % '
              f'(unconstrained {100 * err_u:.2f} %, consistent '
              f'{check_consistency(H_u).consistent}), mass {100 * err["mass"]:.3f} %, '
              f'com {1e3 * err["com"]:.3f} mm, force weight {est.force_weight:.3f}')
        worst = max(worst, err['inertia'])
    print(f'{name}: worst inertia error {100 * worst:.2f} %, unconstrained estimate '
          f'inconsistent in {unconstrained_inconsistent} of 5')
    assert worst < 0.05


def test_constrained_solution_satisfies_kkt():
    # min J s.t. H >= 0: grad J(H*) = Z >= 0, <Z, H*> = 0 (the barrier's limit)
    samples = _samples(simulate.light_tool_body(), seed=2)
    sums = estimator.FayetSums()
    sums.add(samples.Psi, samples.Gamma, samples.weights)
    res = consistent_solve(sums)
    assert res.active and check_consistency(res.H).positive_definite
    assert not check_consistency(res.H_unconstrained).positive_definite
    Z = sums.gradient(res.H)
    scale = np.abs(sums.B).max()
    assert np.linalg.eigvalsh(Z).min() > -1e-6 * scale
    assert abs(np.sum(Z * res.H)) < 1e-6 * scale * np.abs(res.H).max()
    assert sums.J(res.H) >= sums.J(res.H_unconstrained)


def test_consistent_input_is_left_alone(noisy_recording):
    pre = Preprocessor()
    rec = noisy_recording
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    s = pre.finish()
    sums = estimator.FayetSums()
    sums.add(s.Psi, s.Gamma, s.weights)
    res = consistent_solve(sums)
    assert not res.active and res.distance == 0.0
    np.testing.assert_array_equal(res.H, res.H_unconstrained)
