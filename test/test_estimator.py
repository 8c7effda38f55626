"""The sums, the paper's conjugate gradients and the estimator: against a dense solve, the
derivative of J, additivity of the sums, warm starts, forgetting, the state file."""

from __future__ import annotations

import numpy as np
import pytest
from support import NOISY, payload_recording, preprocess, sums_of

from fayet_ros.core import solvers
from fayet_ros.core.estimator import Estimator, EstimatorSettings
from fayet_ros.core.layout import INERTIAL, WITH_BIAS
from fayet_ros.core.sums import FayetSums

LAYOUTS = pytest.mark.parametrize('layout', [INERTIAL, WITH_BIAS], ids=['H', 'H+bias'])


@pytest.fixture(scope='module')
def noisy_samples():
    return preprocess(payload_recording(noise=NOISY, duration=20.0, seed=11))


@LAYOUTS
def test_cg_agrees_with_direct_solve(noisy_samples, layout):
    sums = sums_of(noisy_samples)
    result = solvers.solve(sums, layout=layout)
    Z_direct = solvers.direct_solve(sums, layout)
    rel = np.abs(result.Z - Z_direct).max() / np.abs(Z_direct).max()
    assert result.converged
    assert rel < 1e-7 if layout.bias else rel < 1e-10
    if not layout.bias:
        # the dimension of the space: exact termination (up to rounding) from a cold start
        assert result.iterations <= 10


@LAYOUTS
def test_gradient_is_derivative_of_J(noisy_samples, layout):
    sums = sums_of(noisy_samples)
    rng = np.random.default_rng(0)
    Z = layout.project(solvers.direct_solve(sums, layout) + 1e-3 * rng.normal(size=(4, 4)))
    D = layout.project(rng.normal(size=(4, 4)))
    eps = 1e-6
    numeric = (sums.J(Z + eps * D) - sums.J(Z - eps * D)) / (2 * eps)
    analytic = float(np.sum(sums.gradient(Z, layout) * D))
    assert numeric == pytest.approx(analytic, rel=1e-6)
    # L is self-adjoint in <A, B> = tr(A B^T) (the paper's section 3) and positive
    E = layout.project(rng.normal(size=(4, 4)))
    assert np.sum(sums.L(D) * E) == pytest.approx(np.sum(D * sums.L(E)), rel=1e-12)
    assert np.sum(sums.L(D) * D) > 0
    # the normal equations are J in coordinates: J(Z) = 1/2 x^T N x - b^T x + c
    N, b = sums.normal_equations(layout)
    x = layout.pack(Z)
    np.testing.assert_allclose(layout.unpack(x), Z, rtol=0, atol=1e-15)
    assert 0.5 * x @ N @ x - b @ x + sums.c == pytest.approx(sums.J(Z), abs=1e-12 * sums.c)


def test_bias_is_recovered_from_exact_samples():
    # the sensor adds a constant wrench in its own axes: the 16 unknowns recover it exactly
    from support import GRAVITY, payload_body

    from fayet_ros import sim
    from fayet_ros.core import fayet

    body = payload_body()
    t = np.linspace(0.0, 20.0, 2001)
    m = sim.SumOfSines.robot_excitation(np.random.default_rng(7)).sample(t)
    force, torque = sim.inverse_dynamics(body, m, GRAVITY)
    b_F, b_M = np.array([2.0, -1.5, 3.0]), np.array([0.1, -0.05, 0.08])
    sums = FayetSums()
    sums.add(
        fayet.psi(m.R, m.R_dd, m.T_dd, GRAVITY),
        fayet.gamma(torque + b_M, force + b_F),
        np.full(t.size, t[1] - t[0]),
    )
    Z = solvers.solve(sums, layout=WITH_BIAS).Z
    x = WITH_BIAS.pack(Z)
    np.testing.assert_allclose(
        WITH_BIAS.pack(Z)[:10], INERTIAL.pack(body.pseudo_inertia), rtol=0, atol=1e-8
    )
    np.testing.assert_allclose(x[10:13], b_F, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x[13:16], b_M, rtol=0, atol=1e-8)
    # without the bias in the model the same data give a wrong mass
    H = solvers.solve(sums).H
    assert abs(H[3, 3] - body.mass) > 0.05 * body.mass


def test_merged_halves_equal_whole(noisy_samples):
    n = len(noisy_samples)
    whole = sums_of(noisy_samples)
    merged = sums_of(noisy_samples, slice(0, n // 3)).merge(
        sums_of(noisy_samples, slice(n // 3, n))
    )
    for name in ('P', 'Q', 'X', 'C', 'G'):
        a, b = getattr(merged, name), getattr(whole, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    assert merged.c == pytest.approx(whole.c, rel=1e-12)
    assert merged.duration == pytest.approx(whole.duration, rel=1e-12)
    assert merged.count == whole.count


def test_warm_start_takes_fewer_iterations(noisy_samples):
    # the property behind the node's warm starts: started from the last window's solution, CG
    # needs no more iterations than from zero on the same sums, and fewer on the whole; cold
    # it stops within the dimension of the space (10: exact termination). (The mean counts
    # are a figure of make bench, bench/bench_core.py.)
    n = len(noisy_samples)
    # the paper's J (fixed force weight 1), so that warm and cold solve the same problem
    est = Estimator(EstimatorSettings(force_weight=1.0, consistent=False))
    warm, cold = [], []
    step = 200  # 1 s of 200 Hz samples
    for i in range(0, n, step):
        sl = slice(i, min(i + step, n))
        est.update(noisy_samples.Psi[sl], noisy_samples.Gamma[sl], noisy_samples.weights[sl])
        if est.sums.duration < 3.0:
            continue
        cold.append(solvers.solve(est.sums).iterations)
        warm.append(est.solve().iterations)
    warm, cold = np.array(warm), np.array(cold)
    assert warm.size >= 15 and np.all(warm <= cold), (warm, cold)
    assert warm.sum() < cold.sum() and cold.max() <= 10, (warm, cold)


def test_forgetting_weights_recent_data():
    est = Estimator(EstimatorSettings(half_life=2.0))
    Psi = np.zeros((10, 4, 4))
    Psi[:, 0, 3] = 1.0
    est.update(Psi, np.zeros((10, 4, 4)), np.full(10, 0.2))  # 2 s of data
    est.update(Psi, np.zeros((10, 4, 4)), np.full(10, 0.2))  # 2 s more: old data halves
    assert est.sums.duration == pytest.approx(2.0 * 0.5 + 2.0, rel=1e-12)


def test_sums_round_trip_and_validation(noisy_samples):
    sums = sums_of(noisy_samples, slice(0, 500))
    back = FayetSums.from_arrays(sums.to_arrays())
    for name in ('P', 'Q', 'X', 'C', 'G'):
        np.testing.assert_array_equal(getattr(back, name), getattr(sums, name))
    assert (back.c, back.duration, back.count) == (sums.c, sums.duration, sums.count)
    arrays = sums.to_arrays()
    arrays['Q'] = np.zeros((4, 4))
    with pytest.raises(ValueError, match='Q'):
        FayetSums.from_arrays(arrays)
    with pytest.raises(ValueError, match='rtol'):
        solvers.SolverSettings(rtol=0.0, atol=0.0)


@pytest.mark.parametrize('bias', [False, True], ids=['H', 'H+bias'])
def test_state_save_and_load(tmp_path, noisy_samples, bias):
    est = Estimator(EstimatorSettings(bias=bias))
    est.update(noisy_samples.Psi, noisy_samples.Gamma, noisy_samples.weights)
    est.solve()
    path = tmp_path / 'state.npz'
    est.save(path, wrench_frame='body')
    other = Estimator(EstimatorSettings(bias=bias))
    other.load(path, wrench_frame='body')
    np.testing.assert_array_equal(other.sums.Q, est.sums.Q)
    for mine, theirs in zip(other.ladder, est.ladder, strict=True):
        np.testing.assert_array_equal(mine.scores.Y0, theirs.scores.Y0)
        np.testing.assert_array_equal(mine.scores.last, theirs.scores.last)
        np.testing.assert_array_equal(mine.current.Q, theirs.current.Q)  # the block being filled
    np.testing.assert_array_equal(other.Z, est.Z)
    assert other.force_weight == est.force_weight
    # the restored estimator goes on exactly as the original would
    other.solve()
    est.solve()
    np.testing.assert_allclose(other.Z, est.Z, rtol=1e-12, atol=1e-15)
    # incompatible, corrupt, missing: refused with a reason, the estimator unchanged
    with pytest.raises(ValueError, match='wrench_frame'):
        Estimator(EstimatorSettings(bias=bias)).load(path, wrench_frame='world')
    with pytest.raises(ValueError, match='unknowns'):
        Estimator(EstimatorSettings(bias=not bias)).load(path, wrench_frame='body')
    path.write_bytes(path.read_bytes()[:1000])
    fresh = Estimator()
    with pytest.raises(ValueError, match='not readable'):
        fresh.load(path)
    assert fresh.sums.count == 0
    with pytest.raises(ValueError, match='no state file'):
        fresh.load(tmp_path / 'missing.npz')
    assert not list(tmp_path.glob('.fayet_state_*'))  # no temporary left behind


def test_state_file_missing_arrays_is_refused(tmp_path):
    path = tmp_path / 'partial.npz'
    np.savez(
        path,
        format=np.array(Estimator.STATE_FORMAT),
        unknowns=np.array(10),
        block_lengths=np.array(EstimatorSettings().block_lengths),
        P=np.zeros((4, 4)),
    )
    with pytest.raises(ValueError, match='lacks|Expected array'):
        Estimator().load(path)


def test_sums_accumulated_in_place_equal_the_merge(noisy_samples):
    # the estimator's pieces go into the sums of every block length in place: the same
    # numbers, to the last bit, as FayetSums.merge
    from dataclasses import fields

    from fayet_ros.core.ladder import accumulate

    n = len(noisy_samples)
    into = sums_of(noisy_samples, slice(0, n // 3))
    piece = sums_of(noisy_samples, slice(n // 3, n))
    merged = into.merge(piece)
    before = piece.copy()
    accumulate(into, piece)
    for f in fields(FayetSums):
        np.testing.assert_array_equal(getattr(into, f.name), getattr(merged, f.name), f.name)
        np.testing.assert_array_equal(getattr(piece, f.name), getattr(before, f.name), f.name)
    assert into.count == merged.count == n


def _sums_by_definition(Psi, Gamma, w, D) -> dict[str, object]:  # noqa: ANN001
    """The integrals of FayetSums as written in its module docstring, sample by sample."""
    M, F = Gamma[:, :3, :3], Gamma[:, :3, 3]
    DM, DF = D[:, :3, :3], D[:, :3, 3]
    return {
        'P': np.einsum('n,nki,nkj->ij', w, Psi, Psi),
        'Q': np.einsum('n,na,nb->ab', w, Psi.reshape(-1, 16), Psi.reshape(-1, 16)),
        'X': np.einsum('n,nki,nkj->ij', w, Psi, Gamma),
        'C': np.einsum('n,nij->ij', w, Psi),
        'G': np.einsum('n,nij->ij', w, Gamma),
        'Xd': np.einsum('n,nki,nkj->ij', w, Psi, D),
        'Gd': np.einsum('n,nij->ij', w, D),
        'c_torque': 0.25 * np.einsum('n,nij,nij->', w, M, M),
        'c_force': 0.5 * np.einsum('n,ni,ni->', w, F, F),
        'e_torque': 0.25 * np.einsum('n,nij,nij->', w, M, DM),
        'e_force': 0.5 * np.einsum('n,ni,ni->', w, F, DF),
        'a_torque': 0.25 * np.einsum('n,nij,nij->', w, DM, DM),
        'a_force': 0.5 * np.einsum('n,ni,ni->', w, DF, DF),
        'duration': w.sum(),
    }


def test_sums_of_a_batch_cut_into_pieces_equal_their_definition(noisy_samples):
    # the estimator prepares a batch once (SampleRows) and adds it piece by piece
    # (add_rows): each piece's sums are the integrals of its samples, and add() of the
    # piece gives the same numbers to the last bit
    from fayet_ros.core.sums import SampleRows

    s = noisy_samples[:3000]
    rng = np.random.default_rng(4)
    cuts = np.unique(np.concatenate([[0, 1, 2], rng.integers(0, len(s), 60), [len(s)]]))
    for D in (s.dGamma, None):
        rows = SampleRows(s.Psi, s.Gamma, s.weights, D)
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            piece, alone = FayetSums(), FayetSums()
            piece.add_rows(rows, int(a), int(b))
            alone.add(s.Psi[a:b], s.Gamma[a:b], s.weights[a:b], None if D is None else D[a:b])
            zero = np.zeros_like(s.Gamma[a:b])
            want = _sums_by_definition(
                s.Psi[a:b], s.Gamma[a:b], s.weights[a:b], zero if D is None else D[a:b]
            )
            for name, value in want.items():
                got = getattr(piece, name)
                scale = np.abs(value).max() or 1.0
                np.testing.assert_allclose(got, value, rtol=0, atol=1e-13 * scale, err_msg=name)
                np.testing.assert_array_equal(got, getattr(alone, name), name)
            assert piece.count == b - a
    with pytest.raises(ValueError, match='dGamma'):
        SampleRows(s.Psi, s.Gamma, s.weights, s.dGamma[:, :3])
