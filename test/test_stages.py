"""Each preprocessing stage alone, and the Preprocessor against a plain reference computation."""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.polynomial import polynomial as P
import pytest

from fayet_ros import sim
from fayet_ros.core import fayet
from fayet_ros.core.samples import concat
from fayet_ros.preprocess.preprocessor import (
    Preprocessor,
    PreprocessSettings,
    quaternion_to_matrix,
)
from fayet_ros.preprocess.stages import align, derivatives, epochs, fir, poses, reorder, validate
from fayet_ros.preprocess.stages.records import (
    AlignedSamples,
    KinematicSamples,
    PoseSamples,
    WrenchSamples,
)

GRAVITY = (0.0, 0.0, -9.81)
MS = 1_000_000  # ns


# ------------------------------------------------------------------ validation
def test_validation_counts_each_cause():
    rej, ev = Counter(), Counter()
    st = np.array([1, 0, 3, 4, 5, 6]) * MS
    pos = np.zeros((6, 3))
    pos[2, 1] = np.nan
    q = np.tile([0.0, 0.0, 0.0, 1.0], (6, 1))
    q[3] = 0.0  # zero quaternion
    q[4] *= 2.0  # unnormalised
    q[5, 0] = np.inf
    n, s, T, qq = validate.valid_poses(st, pos, q, rej, ev)
    assert n == 6
    np.testing.assert_array_equal(s, np.array([1, 5]) * MS)
    np.testing.assert_array_equal(qq, [[0, 0, 0, 1.0], [0, 0, 0, 1.0]])
    assert rej == Counter(pose_zero_stamp=1, pose_nonfinite=2, pose_zero_quaternion=1)
    assert ev['pose_quaternion_normalised'] == 1
    n, s, w = validate.valid_wrenches([1, 2], [[1, 2, 3], [4, 5, np.nan]], np.ones((2, 3)), rej)
    assert (n, s.tolist(), w.tolist()) == (2, [1], [[1, 2, 3, 1, 1, 1.0]])
    assert rej['wrench_nonfinite'] == 1
    with pytest.raises(ValueError, match='equal length, got 2, 1, 2'):
        validate.valid_wrenches([1, 2], [[1, 2, 3]], np.ones((2, 3)), rej)


# ------------------------------------------------------------------ reorder
def test_reorder_buffer_sorts_rejects_late_and_dedups():
    rej = Counter()
    buf = reorder.ReorderBuffer(((2,),), 10 * MS, rej, 'x')
    st = np.array([5, 1, 3, 2, 3, 4]) * MS
    v = np.arange(12.0).reshape(6, 2)
    buf.push(st, v)
    assert rej['x_duplicate'] == 1  # the second stamp 3: the first pushed (row 2) is kept
    s, (vals,) = buf.release(flush=False)
    assert s.size == 0  # nothing is 10 ms older than the newest yet
    buf.push(np.array([14, 13]) * MS, np.array([[-1, -1], [-2, -2.0]]))
    s, (vals,) = buf.release(flush=False)  # newest 14 ms: releases stamps <= 4 ms
    np.testing.assert_array_equal(s, np.array([1, 2, 3, 4]) * MS)
    np.testing.assert_array_equal(vals, v[[1, 3, 2, 5]])  # values move with their stamps
    buf.push(np.array([4, 2, 6]) * MS, np.zeros((3, 2)))  # 4 and 2 come too late
    assert rej['x_out_of_order'] == 2
    s, (vals,) = buf.release(flush=True)
    np.testing.assert_array_equal(s, np.array([5, 6, 13, 14]) * MS)
    np.testing.assert_array_equal(vals, [v[0], [0, 0], [-2, -2], [-1, -1]])
    assert len(buf) == 0


# ------------------------------------------------------------------ epochs
def _frames(rej):
    return epochs.TimeFrames({'pose': ((1,),), 'wrench': ((1,),)}, 1000 * MS, rej)


def _admit(frames, name, stamps):
    stamps = np.asarray(stamps, np.int64)
    out = frames.admit(name, stamps, stamps[:, None].astype(float))
    return np.concatenate([b[0] for b in out]) if out else np.zeros(0, np.int64)


def test_epochs_confirm_a_jump_back_after_ten_agreeing_stamps():
    rej = Counter()
    fr = _frames(rej)
    base = 100_000 * MS
    np.testing.assert_array_equal(
        _admit(fr, 'pose', base + np.arange(50) * 10 * MS), base + np.arange(50) * 10 * MS
    )
    _admit(fr, 'wrench', base + np.arange(50) * 10 * MS)
    back = base - 3600_000 * MS + np.arange(20) * 10 * MS  # the clock restarts 1 h earlier
    n = epochs.CONFIRM_SAMPLES
    assert _admit(fr, 'pose', back[: n - 1]).size == 0  # held as candidates
    assert not fr.must_advance(flush=False)
    assert _admit(fr, 'pose', back[n - 1 : n]).size == 0  # confirmed, queued for epoch 1
    assert fr.epoch == 0 and not fr.must_advance(flush=False)  # the wrench has not jumped
    _admit(fr, 'wrench', back[:n])
    assert fr.must_advance(flush=False)
    handed = fr.advance()
    assert fr.epoch == 1
    np.testing.assert_array_equal(np.concatenate([b[0] for b in handed['pose']]), back[:n])
    np.testing.assert_array_equal(np.concatenate([b[0] for b in handed['wrench']]), back[:n])
    np.testing.assert_array_equal(_admit(fr, 'pose', back[n:]), back[n:])  # now current
    assert sum(rej.values()) == 0


def test_epochs_reject_a_lone_outlier_and_follow_a_jump_forward():
    rej = Counter()
    fr = _frames(rej)
    base = 100_000 * MS
    st = base + np.arange(30) * 10 * MS
    st[10] = base - 60_000 * MS  # a lone stamp a minute old
    st[20] = base + 90_000 * MS  # and one 90 s ahead
    got = _admit(fr, 'pose', st)
    np.testing.assert_array_equal(got, np.delete(st, [10, 20]))
    assert rej['pose_stamp_outlier'] == 2
    # ten agreeing stamps 5 s ahead: a gap (the same epoch), not a new one
    ahead = base + 5000 * MS + np.arange(12) * 10 * MS
    np.testing.assert_array_equal(_admit(fr, 'pose', ahead), ahead)
    assert fr.epoch == 0 and not fr.must_advance(flush=True)
    # candidates still held at the end are outliers
    _admit(fr, 'pose', base - 60_000 * MS + np.arange(3) * MS)
    fr.drop_candidates()
    assert rej['pose_stamp_outlier'] == 5


def test_epochs_advance_alone_once_the_other_stream_went_on():
    rej = Counter()
    fr = _frames(rej)
    base = 100_000 * MS
    _admit(fr, 'pose', base + np.arange(10) * 10 * MS)
    _admit(fr, 'wrench', base + np.arange(10) * 10 * MS)
    _admit(fr, 'pose', base - 3600_000 * MS + np.arange(10) * 10 * MS)  # only the pose jumps
    assert not fr.must_advance(flush=False)  # marks the wrench's newest stamp
    _admit(fr, 'wrench', base + 100 * MS + np.arange(50) * 10 * MS)  # 0.59 s on: not yet
    assert not fr.must_advance(flush=False)
    _admit(fr, 'wrench', base + 700 * MS + np.arange(50) * 10 * MS)  # 1.19 s > jump
    assert fr.must_advance(flush=False)


# ------------------------------------------------------------------ derivatives
def test_kinematic_samples_are_exact_on_polynomials():
    """Psi quadratic in t: the stencil (exact below degree 2s) gives T_dd and R_dd exactly,
    and the window mean by the quadratic interpolant is exact too. Two motions: T quartic
    (cubic for s = 2) with R constant, and T linear with R = R0 + t^2 B (not a rotation: the
    stage only needs the algebra)."""
    rng = np.random.default_rng(21)
    n, h = 40, 0.005
    t = np.arange(n) * h + rng.uniform(-0.3, 0.3, n) * h  # jittered stamps
    R0 = quaternion_to_matrix(rng.normal(size=4))
    B = rng.normal(size=(3, 3))
    quartic = rng.normal(size=(5, 3))  # T(t) = Σ_k c_k t^k
    linear = np.r_[rng.normal(size=(2, 3)), np.zeros((3, 3))]
    x, gw = np.polynomial.legendre.leggauss(4)  # exact for the quadratic Psi
    for cT, b in [(quartic, 0.0), (linear, 1.0)]:
        R = R0 + b * t[:, None, None] ** 2 * B
        for s in (2, 3):
            c = cT[: min(5, 2 * s)]  # degree < 2s (stencil), T_dd at most quadratic (mean)
            ks = derivatives.kinematic_samples(PoseSamples(t, P.polyval(t, c).T, R), s, GRAVITY)
            S = s + 1
            np.testing.assert_array_equal(ks.t, t[S : n - S])
            np.testing.assert_allclose(
                ks.lo, 0.5 * (t[S - 1 : n - S - 1] + t[S : n - S]), rtol=1e-15
            )
            np.testing.assert_allclose(
                ks.hi, 0.5 * (t[S : n - S] + t[S + 1 : n - S + 1]), rtol=1e-15
            )
            np.testing.assert_allclose(ks.weight, ks.hi - ks.lo, rtol=0, atol=1e-15)  # [s]
            np.testing.assert_array_equal(ks.R, R[S : n - S])
            # reference: the mean over (lo, hi] of the exact Psi, by Gauss-Legendre
            tq = 0.5 * (ks.lo + ks.hi)[:, None] + 0.5 * (ks.hi - ks.lo)[:, None] * x  # (m, 4)
            Rq = R0 + b * tq[..., None, None] ** 2 * B
            Tdd = P.polyval(tq, P.polyder(c, 2)).transpose(1, 2, 0)  # (m, 4, 3)
            Psi_q = fayet.psi(Rq, np.broadcast_to(2 * b * B, Rq.shape), Tdd, GRAVITY)
            ref = np.einsum('q,mqij->mij', gw / 2, Psi_q)[:, :3, :]
            # rounding only: the stencil's weights ~ 1/h^2 = 4e4 times values ~ 1 cancel
            np.testing.assert_allclose(ks.Psi, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_stencil_leaves_the_centre_out():
    s = 3
    offs = derivatives.stencil_offsets(s)
    assert 0 not in offs and offs.size == 2 * s
    # f = t^5: exact (degree < 6); f = t^6: not (so the order claim is sharp)
    w = derivatives.stencil_weights(0.01 * offs)
    assert w @ (0.01 * offs) ** 5 == pytest.approx(0.0, abs=1e-12)
    assert abs(w @ (0.01 * offs) ** 6) > 1e-9


# ------------------------------------------------------------------ pose runs
def _pose_stream(n, h=0.005, seed=3):
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(seed))
    t = np.arange(n) * h
    m = motion.sample(t)
    return PoseSamples(t, m.T, m.R), motion


def test_pose_runs_fill_holes_split_at_dropouts_and_stream():
    full, motion = _pose_stream(400)
    keep = np.ones(400, bool)
    keep[[100, 200, 201]] = False  # one, and two in a row: filled
    keep[300:305] = False  # five: 30 ms, a dropout (max_gap 0.02 s)
    ev = Counter()
    runs = poses.PoseRuns(3, 0.02, GRAVITY, ev)
    seen = full[keep]
    pieces = [(0, 101), (101, 250), (250, 395)]  # 101: the chunk ends right after a hole
    ks = concat([runs.push(seen[a:b], flush=b == len(seen)) for a, b in pieces])
    assert ev['pose_interpolated'] == 3
    S = 4
    # every pose time with its stencil inside one run, the filled ones included
    t = full.t
    expect = np.concatenate([t[S : 300 - S], t[305 + S : 400 - S]])
    np.testing.assert_allclose(ks.t, expect, rtol=0, atol=1e-12)
    # the filled-in poses are the cubic through t_{i-1}, t_i, t_{i+1}, t_{i+2}: error
    # |Π_k (t - t_k)| / 4! |R''''| with Π = 4 h^4 (one missing) or 12 h^4 (two), R'''' from
    # fourth differences of the true rotation
    h = 0.005
    d4 = np.abs(np.diff(full.R, 4, axis=0)).max() / h**4
    ref = motion.sample(t[[100, 200, 201]])
    filled = np.searchsorted(ks.t, t[[100, 200, 201]] - 1e-9)
    err = np.abs(ks.R[filled] - ref.R).max(axis=(1, 2))
    bound = np.array([4, 12, 12]) * h**4 / 24 * d4
    assert np.all(err <= 1.1 * bound), (err, bound)
    assert np.all(err > 0.01 * bound)  # and it is the cubic's error, not something smaller


def test_fill_holes_waits_for_two_samples_after_a_hole_at_the_end():
    full, _ = _pose_stream(30)
    seg = full[np.r_[0:20, 21:22]]  # a hole, then only one sample
    out, held, filled = poses.fill_holes(seg, 0.005, 0.05, flush=False)
    assert filled == 0 and len(out) == 20 and len(held) == 1
    out, held, filled = poses.fill_holes(full[np.r_[0:20, 21:24]], 0.005, 0.05, flush=False)
    assert filled == 1 and len(out) == 24 and len(held) == 0


# ------------------------------------------------------------------ alignment
def _window_mean_reference(tw, vw, lo, hi):
    # integrate the interpolant piece by piece between its breakpoints (trapezoids, exact)
    out = []
    for a, b in zip(lo, hi, strict=True):
        x = np.concatenate([[a], tw[(tw > a) & (tw < b)], [b]])
        y = np.stack([np.interp(x, tw, vw[:, c]) for c in range(vw.shape[1])], 1)
        out.append((0.5 * (y[1:] + y[:-1]) * np.diff(x)[:, None]).sum(0) / (b - a))
    return np.array(out)


@pytest.mark.parametrize('world', [False, True])
def test_alignment_averages_a_piecewise_linear_wrench_exactly(world):
    rng = np.random.default_rng(8)
    tw = np.cumsum(rng.uniform(0.0005, 0.0015, 600))  # ~1 kHz, uneven
    vw = rng.normal(size=(600, 6))  # any samples: their interpolant is piecewise linear
    tp = np.arange(0.01, tw[-1] - 0.01, 0.005)
    lo, hi = tp - 0.0025, tp + 0.0025
    R = quaternion_to_matrix(rng.normal(size=(tp.size, 4)))
    ks = KinematicSamples(tp, lo, hi, hi - lo, rng.normal(size=(tp.size, 3, 4)), R)
    rej = Counter()
    win = align.WrenchWindows(0.05, -1.0, world, rej)
    win.add_kinematics(ks)
    got = []
    for a, b in [(0, 150), (150, 151), (151, 600)]:  # the wrench in pieces
        win.add_wrench(WrenchSamples(tw[a:b], vw[a:b]))
        got.append(win.release())
    win.close()
    got.append(win.release())
    Gamma = np.concatenate([g.Gamma for g in got])
    np.testing.assert_array_equal(np.concatenate([g.t for g in got]), tp)
    np.testing.assert_array_equal(np.concatenate([g.Psi for g in got])[:, :3], ks.Psi)
    mean = _window_mean_reference(tw, vw, lo, hi)
    F, M = -mean[:, :3], -mean[:, 3:]  # wrench_sign -1
    if world:  # to B axes: R^T v
        F, M = np.einsum('nji,nj->ni', R, F), np.einsum('nji,nj->ni', R, M)
    np.testing.assert_allclose(Gamma, fayet.gamma_body(M, F), rtol=0, atol=1e-12)
    assert sum(rej.values()) == 0


def test_alignment_rejects_windows_without_wrench():
    tw = np.r_[np.arange(0.0, 0.1, 0.001), np.arange(0.2, 0.3, 0.001)]  # a 0.1 s dropout
    vw = np.ones((tw.size, 6))
    tp = np.arange(0.0, 0.35, 0.005)
    ks = KinematicSamples(
        tp,
        tp - 0.0025,
        tp + 0.0025,
        np.full(tp.size, 0.005),
        np.zeros((tp.size, 3, 4)),
        np.broadcast_to(np.eye(3), (tp.size, 3, 3)),
    )
    rej = Counter()
    win = align.WrenchWindows(0.05, 1.0, False, rej)
    win.add_kinematics(ks)
    win.add_wrench(WrenchSamples(tw, vw))
    win.close()
    out = win.release()
    covered = (tp - 0.0025 >= 0.0) & (tp + 0.0025 <= 0.099) | (tp - 0.0025 >= 0.2) & (
        tp + 0.0025 <= 0.299
    )
    np.testing.assert_array_equal(out.t, tp[covered])
    assert rej['pose_no_wrench'] == tp.size - covered.sum()
    np.testing.assert_allclose(out.Gamma[:, 0, 3], 1.0, rtol=1e-14)


# ------------------------------------------------------------------ filter
def _aligned(t, rng):
    Psi = np.zeros((t.size, 4, 4))
    Psi[:, :3] = rng.normal(size=(t.size, 3, 4))
    G = fayet.gamma_body(rng.normal(size=(t.size, 3)), rng.normal(size=(t.size, 3)))
    return AlignedSamples(Psi, G, np.full(t.size, 0.005), t)


def test_fir_keeps_only_whole_windows_of_unbroken_runs():
    rng = np.random.default_rng(4)
    t = np.arange(1000) * 0.005
    t = np.delete(t, np.r_[400, 700:703])  # breaks: one sample missing, then three
    s = _aligned(t, rng)
    lp = fir.LowPass(4.0, 'valid')
    outs = [
        lp(AlignedSamples(s.Psi[a:b], s.Gamma[a:b], s.weight[a:b], s.t[a:b]), flush=b == t.size)
        for a, b in [(0, 10), (10, 333), (333, t.size)]
    ]
    assert lp.rate == pytest.approx(200.0, rel=1e-12)
    N = lp.taps.size
    assert N == fir.lowpass_taps(4.0, lp.rate).size == 183
    got_t = np.concatenate([o.t for o in outs])
    # runs: [0, 400), [401, 700), [703, 1000): outputs from the N-th sample of each run on
    runs = [
        t[(t >= a * 0.005 - 1e-9) & (t < b * 0.005 - 1e-9)]
        for a, b in [(0, 400), (401, 700), (703, 1000)]
    ]
    np.testing.assert_array_equal(got_t, np.concatenate([r[N - 1 :] for r in runs]))
    # values: the causal convolution over the whole stream (zero initial state)
    x = fir._channels(s)
    y = np.stack([np.convolve(x[:, c], lp.taps)[: t.size] for c in range(18)], 1)
    keep = np.isin(t, got_t)
    got_x = np.concatenate([fir._channels(o) for o in outs])
    np.testing.assert_allclose(got_x, y[keep], rtol=0, atol=1e-13 * np.abs(y).max())


def test_fir_full_edges_keep_partial_windows_and_the_tail():
    rng = np.random.default_rng(5)
    t = np.arange(300) * 0.01
    s = _aligned(t, rng)
    lp = fir.LowPass(4.0, 'full')
    out = lp(s, flush=True)
    assert lp.rate == pytest.approx(100.0)
    N = lp.taps.size
    assert len(out) == 300 + N - 1
    np.testing.assert_allclose(out.t[300:], t[-1] + 0.01 * np.arange(1, N), rtol=1e-15)
    x = fir._channels(s)
    y = np.stack([np.convolve(x[:, c], lp.taps) for c in range(18)], 1)
    np.testing.assert_allclose(fir._channels(out), y, rtol=0, atol=1e-13 * np.abs(y).max())
    # and the cutoff is held below 0.4 of a slow rate
    lp = fir.LowPass(4.0, 'valid')
    lp(_aligned(np.arange(100) * 0.2, rng), flush=True)  # 5 Hz
    assert lp.taps.size == fir.lowpass_taps(0.4 * lp.rate, lp.rate).size


# ------------------------------------------------------------------ the whole pipeline
def _reference_pipeline(rec, rate):
    """Plain, loop-level reference of the default pipeline on clean, uniform streams."""
    t0 = rec.pose_stamps[0]
    tp = (rec.pose_stamps - t0) * 1e-9
    tw = (rec.wrench_stamps - t0) * 1e-9
    R = quaternion_to_matrix(rec.quaternions)
    T = rec.positions
    s, S, h = 3, 4, float(np.median(np.diff(tp)))
    offs = np.r_[-3, -2, -1, 1, 2, 3] * h
    V = np.vander(offs, 6, increasing=True).T / np.array([1, 1, 2, 6, 24, 120.0])[:, None]
    w = np.linalg.solve(V, np.eye(6)[2])  # Σ w_j offs_j^k / k! = [k == 2]
    n = tp.size
    Psi = np.zeros((n, 4, 4))
    for i in range(s, n - s):
        nb = i + np.r_[-3, -2, -1, 1, 2, 3]
        Rdd = np.tensordot(w, R[nb], 1)
        Tdd = w @ T[nb]
        Psi[i, :3, :3] = R[i].T @ Rdd
        Psi[i, :3, 3] = R[i].T @ (Tdd - np.array(GRAVITY))
    idx = np.arange(S, n - S)
    Psi_box = (Psi[idx - 1] + 22 * Psi[idx] + Psi[idx + 1]) / 24
    lo, hi = 0.5 * (tp[idx - 1] + tp[idx]), 0.5 * (tp[idx] + tp[idx + 1])
    ok = (lo >= tw[0]) & (hi <= tw[-1])
    idx, Psi_box, lo, hi = idx[ok], Psi_box[ok], lo[ok], hi[ok]
    mean = _window_mean_reference(tw, np.c_[rec.forces, rec.torques], lo, hi)
    Gamma = fayet.gamma_body(mean[:, 3:], mean[:, :3])
    taps = fir.lowpass_taps(4.0, rate)
    x = np.c_[
        Psi_box[:, :3].reshape(-1, 12),
        np.c_[Gamma[:, 2, 1], Gamma[:, 0, 2], Gamma[:, 1, 0], Gamma[:, :3, 3]],
    ]
    y = np.stack([np.convolve(x[:, c], taps)[: x.shape[0]] for c in range(18)], 1)
    y = y[taps.size - 1 :]
    Psi_f = np.zeros((y.shape[0], 4, 4))
    Psi_f[:, :3] = y[:, :12].reshape(-1, 3, 4)
    return Psi_f, fayet.gamma_body(y[:, 12:15], y[:, 15:18]), rec.pose_stamps[idx][taps.size - 1 :]


def test_preprocessor_equals_a_plain_reference_computation():
    rec = sim.payload_experiment(
        duration=6.0,
        gravity=GRAVITY,
        noise=sim.Noise(1e-4, 1e-3, 0.2, 0.01),
        rng=np.random.default_rng(11),
    )
    pre = Preprocessor(PreprocessSettings())
    outs = []
    for k in range(7):  # in chunks
        i = slice(k * rec.pose_stamps.size // 7, (k + 1) * rec.pose_stamps.size // 7)
        j = slice(k * rec.wrench_stamps.size // 7, (k + 1) * rec.wrench_stamps.size // 7)
        pre.push_poses(rec.pose_stamps[i], rec.positions[i], rec.quaternions[i])
        pre.push_wrenches(rec.wrench_stamps[j], rec.forces[j], rec.torques[j])
        outs.append(pre.step())
    outs.append(pre.finish())
    Psi = np.concatenate([o.Psi for o in outs])
    Gamma = np.concatenate([o.Gamma for o in outs])
    stamps = np.concatenate([o.stamps for o in outs])
    Psi_r, Gamma_r, stamps_r = _reference_pipeline(rec, pre.rate)
    np.testing.assert_array_equal(stamps, stamps_r)
    np.testing.assert_allclose(Psi, Psi_r, rtol=0, atol=1e-12 * np.abs(Psi_r).max())
    np.testing.assert_allclose(Gamma, Gamma_r, rtol=0, atol=1e-12 * np.abs(Gamma_r).max())
    np.testing.assert_allclose(np.concatenate([o.weights for o in outs]), 0.005, rtol=1e-9)


@pytest.mark.parametrize(
    'name',
    [
        'core.rotations',
        'preprocess.stages.records',
        'core.stats',
        'preprocess.stages.validate',
        'preprocess.stages.epochs',
        'preprocess.stages.reorder',
        'preprocess.stages.spikes',
        'preprocess.stages.derivatives',
        'preprocess.stages.poses',
        'preprocess.stages.align',
        'preprocess.stages.fir',
        'preprocess.preprocessor',
    ],
)
def test_each_module_imports_alone_without_ros_or_scipy(name):
    # a fresh interpreter per module: an import cycle fails for some first module
    import subprocess
    import sys

    code = f'import fayet_ros.{name}, sys; print(" ".join(sys.modules))'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    mods = {m.split('.')[0] for m in out.stdout.split()}
    assert not mods & {'rclpy', 'rosbags', 'scipy', 'geometry_msgs'}
