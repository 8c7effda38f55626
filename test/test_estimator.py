"""The seed's CG against a direct solve; additivity of the running sums; warm starts."""

from __future__ import annotations

from conftest import NOISY, payload_recording
import numpy as np
import pytest

from fayet_ros import estimator
from fayet_ros.kinematics import Preprocessor, PreprocessSettings


@pytest.fixture(scope='module')
def noisy_samples():
    rec = payload_recording(noise=NOISY, duration=20.0, seed=11)
    pre = Preprocessor(PreprocessSettings())
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    return pre.finish()


def _sums(s, sl=slice(None)):
    sums = estimator.FayetSums()
    sums.add(s.Psi[sl], s.Gamma[sl], s.weights[sl])
    return sums


def test_cg_agrees_with_direct_solve(noisy_samples):
    sums = _sums(noisy_samples)
    result = estimator.conjugate_gradient(sums)
    H_direct = estimator.direct_solve(sums)
    rel = np.abs(result.H - H_direct).max() / np.abs(H_direct).max()
    print(f'CG: {result.iterations} iterations, max relative difference to direct {rel:.1e}')
    assert result.converged
    assert result.iterations <= 10
    assert rel < 1e-10


def test_gradient_is_derivative_of_J(noisy_samples):
    sums = _sums(noisy_samples)
    rng = np.random.default_rng(0)
    H = estimator.direct_solve(sums) + 1e-3 * rng.normal(size=(4, 4))
    H = 0.5 * (H + H.T)
    D = rng.normal(size=(4, 4))
    D = 0.5 * (D + D.T)
    eps = 1e-6
    numeric = (sums.J(H + eps * D) - sums.J(H - eps * D)) / (2 * eps)
    analytic = float(np.sum(sums.gradient(H) * D))
    assert numeric == pytest.approx(analytic, rel=1e-6)
    # L is self-adjoint in <A, B> = tr(A B^T) (seed, section 3) and positive
    E = rng.normal(size=(4, 4))
    E = 0.5 * (E + E.T)
    assert np.sum(sums.L(D) * E) == pytest.approx(np.sum(D * sums.L(E)), rel=1e-12)
    assert np.sum(sums.L(D) * D) > 0


def test_merged_halves_equal_whole(noisy_samples):
    n = len(noisy_samples)
    whole = _sums(noisy_samples)
    merged = _sums(noisy_samples, slice(0, n // 3)).merge(_sums(noisy_samples, slice(n // 3, n)))
    for name in ('P', 'Q', 'X'):
        a, b = getattr(merged, name), getattr(whole, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    assert merged.c == pytest.approx(whole.c, rel=1e-12)
    assert merged.count == whole.count


def test_warm_start_takes_fewer_iterations(noisy_samples):
    # window by window, as the node does: warm vs cold start on the same sums
    n = len(noisy_samples)
    # the seed's J (fixed force weight 1), so that warm and cold solve the same problem
    est = estimator.Estimator(estimator.EstimatorSettings(force_weight=1.0, consistent=False))
    warm, cold = [], []
    step = 200  # 1 s of 200 Hz samples
    for i in range(0, n, step):
        sl = slice(i, min(i + step, n))
        est.update(noisy_samples.Psi[sl], noisy_samples.Gamma[sl], noisy_samples.weights[sl])
        if est.sums.duration < 3.0:
            continue
        cold.append(estimator.conjugate_gradient(est.sums).iterations)
        warm.append(est.solve().iterations)
    print(f'iterations per window: warm mean {np.mean(warm):.1f} (max {max(warm)}), '
          f'cold mean {np.mean(cold):.1f} (max {max(cold)})')
    assert np.mean(warm) < np.mean(cold)


def test_forgetting_weights_recent_data():
    est = estimator.Estimator(estimator.EstimatorSettings(half_life=2.0))
    Psi = np.zeros((10, 4, 4))
    Psi[:, 0, 3] = 1.0
    est.update(Psi, np.zeros((10, 4, 4)), np.full(10, 0.2))  # 2 s of data
    est.update(Psi, np.zeros((10, 4, 4)), np.full(10, 0.2))  # 2 s more: old data halves
    assert est.sums.duration == pytest.approx(2.0 * 0.5 + 2.0, rel=1e-12)


def test_sums_round_trip_and_validation(noisy_samples):
    sums = _sums(noisy_samples, slice(0, 500))
    back = estimator.FayetSums.from_arrays(sums.to_arrays())
    np.testing.assert_array_equal(back.Q, sums.Q)
    arrays = sums.to_arrays()
    arrays['Q'] = np.zeros((4, 4))
    with pytest.raises(ValueError, match='Q'):
        estimator.FayetSums.from_arrays(arrays)
    with pytest.raises(ValueError, match='rtol'):
        estimator.SolverSettings(rtol=0.0, atol=0.0)


def test_state_save_and_load(tmp_path, noisy_samples):
    est = estimator.Estimator()
    est.update(noisy_samples.Psi, noisy_samples.Gamma, noisy_samples.weights)
    est.solve()
    path = tmp_path / 'state.npz'
    est.save(path, wrench_frame='body')
    other = estimator.Estimator()
    other.load(path, wrench_frame='body')
    np.testing.assert_array_equal(other.sums.Q, est.sums.Q)
    np.testing.assert_array_equal(other.scores.Y0, est.scores.Y0)
    np.testing.assert_array_equal(other.scores.last, est.scores.last)
    np.testing.assert_array_equal(other._block.Q, est._block.Q)  # the block being filled
    np.testing.assert_array_equal(other.H, est.H)
    assert other.force_weight == est.force_weight
    # the restored estimator goes on exactly as the original would
    other.solve()
    est.solve()
    np.testing.assert_allclose(other.H, est.H, rtol=1e-12, atol=1e-15)
    # incompatible, corrupt, missing: refused with a reason, the estimator unchanged
    with pytest.raises(ValueError, match='wrench_frame'):
        estimator.Estimator().load(path, wrench_frame='world')
    path.write_bytes(path.read_bytes()[:1000])
    fresh = estimator.Estimator()
    with pytest.raises(ValueError, match='not readable'):
        fresh.load(path)
    assert fresh.sums.count == 0
    with pytest.raises(ValueError, match='no state file'):
        fresh.load(tmp_path / 'missing.npz')
    assert not list(tmp_path.glob('.fayet_state_*'))  # no temporary left behind


def test_state_file_missing_arrays_is_refused(tmp_path):
    path = tmp_path / 'partial.npz'
    np.savez(path, format=np.array(estimator.Estimator.STATE_FORMAT), P=np.zeros((4, 4)))
    with pytest.raises(ValueError, match='lacks|Expected array'):
        estimator.Estimator().load(path)
