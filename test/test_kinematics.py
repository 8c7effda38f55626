"""Streams to estimator samples: derivatives, alignment, filtering, chunking, rejections."""

from __future__ import annotations

from conftest import errors, payload_body, payload_recording
import numpy as np
import pytest

from fayet_ros.core import solvers, stats
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.sums import FayetSums
from fayet_ros.preprocess import preprocessor
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings


def identify(rec, settings=PreprocessSettings(), chunks=1, poses=None, wrenches=None):
    pre = Preprocessor(settings)
    sums = FayetSums()
    ps = poses or (rec.pose_stamps, rec.positions, rec.quaternions)
    ws = wrenches or (rec.wrench_stamps, rec.forces, rec.torques)
    for k in range(chunks):
        i = slice(k * ps[0].size // chunks, (k + 1) * ps[0].size // chunks)
        j = slice(k * ws[0].size // chunks, (k + 1) * ws[0].size // chunks)
        pre.push_poses(ps[0][i], ps[1][i], ps[2][i])
        pre.push_wrenches(ws[0][j], ws[1][j], ws[2][j])
        out = pre.step()
        sums.add(out.Psi, out.Gamma, out.weights)
    out = pre.finish()
    sums.add(out.Psi, out.Gamma, out.weights)
    H = solvers.solve(sums).H
    return InertialParameters.from_pseudo_inertia(H), pre, sums


def test_quaternion_round_trip_and_sign():
    rng = np.random.default_rng(5)
    R = preprocessor.rotation_vector_to_matrix(rng.normal(size=(100, 3)) * 2.0)
    q = preprocessor.matrix_to_quaternion(R)
    np.testing.assert_allclose(preprocessor.quaternion_to_matrix(q), R, atol=1e-14)
    np.testing.assert_allclose(preprocessor.quaternion_to_matrix(-3.0 * q), R, atol=1e-14)
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14
    )


def test_stencil_is_exact_for_polynomials():
    rng = np.random.default_rng(6)
    for s in (2, 3, 4):
        offs = np.concatenate([np.arange(-s, 0), np.arange(1, s + 1)]).astype(float)
        offs += rng.uniform(-0.2, 0.2, size=offs.size)  # jittered stamps
        w = preprocessor.stencil_weights(0.01 * offs)
        coef = rng.normal(size=2 * s)
        f = np.polynomial.polynomial.polyval(0.01 * offs, coef)
        assert w @ f == pytest.approx(2 * coef[2], rel=1e-7)
    # uniform s = 2 is (1, -1, -1, 1) / (3 h^2): the centre sample is not used
    np.testing.assert_allclose(
        preprocessor.stencil_weights(np.array([-2, -1, 1, 2.0])),
        np.array([1, -1, -1, 1]) / 3,
        atol=1e-14,
    )


def test_lowpass_taps():
    h = preprocessor.lowpass_taps(4.0, 200.0)
    assert h.sum() == pytest.approx(1.0, abs=1e-14)
    f = np.fft.rfftfreq(8192, 1 / 200.0)
    gain = np.abs(np.fft.rfft(h, 8192))
    # Kaiser window for 60 dB: ripple about 1e-3 in both bands, transition 2..6 Hz
    assert np.abs(gain[f <= 2.0] - 1).max() < 3e-3
    assert gain[f >= 6.0].max() < 1e-3
    with pytest.raises(ValueError, match='cutoff'):
        preprocessor.lowpass_taps(150.0, 200.0)


def test_chunking_does_not_change_the_result(clean_recording):
    a, _, sa = identify(clean_recording, chunks=1)
    b, _, sb = identify(clean_recording, chunks=37)
    assert sa.count == sb.count
    np.testing.assert_allclose(sb.Q, sa.Q, rtol=1e-12, atol=1e-12 * np.abs(sa.Q).max())
    assert b.mass == pytest.approx(a.mass, rel=1e-12)


def test_clean_recording_accuracy(clean_recording):
    est, pre, sums = identify(clean_recording)
    err = errors(est, payload_body())
    print('clean:', err, 'samples', sums.count)
    assert err['mass'] < 5e-5 and err['com'] < 2e-5 and err['inertia'] < 5e-4
    assert sum(pre.rejected.values()) == 0


def test_no_filter_is_exact_too(clean_recording):
    est, _, _ = identify(clean_recording, PreprocessSettings(cutoff=0.0))
    err = errors(est, payload_body())
    assert err['mass'] < 5e-5 and err['com'] < 2e-5 and err['inertia'] < 5e-4


def test_world_frame_wrench():
    rec = payload_recording(wrench_frame='world', duration=20.0)
    est, _, _ = identify(rec, PreprocessSettings(wrench_frame='world'))
    err = errors(est, payload_body())
    assert err['mass'] < 5e-5 and err['com'] < 2e-5 and err['inertia'] < 2e-3
    # and the reaction-sign option undoes a sensor that reports the opposite wrench
    est, _, _ = identify(
        rec,
        PreprocessSettings(wrench_frame='world', wrench_sign=-1.0),
        wrenches=(rec.wrench_stamps, -rec.forces, -rec.torques),
    )
    assert errors(est, payload_body())['mass'] < 5e-5


def test_jitter_dropout_and_slow_wrench():
    rec = payload_recording(duration=20.0, seed=3)
    rng = np.random.default_rng(9)
    # pose stamps jittered by up to ±0.5 ms (the poses are re-sampled at the jittered times)
    from fayet_ros import sim

    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(3))
    t = np.arange(4001) / 200.0 + rng.uniform(-5e-4, 5e-4, size=4001)
    t[0] = 0.0
    m = motion.sample(t)
    keep = (t < 7.0) | (t > 7.5)  # a 0.5 s dropout of the pose stream
    stamps = sim.STAMP_ORIGIN_NS + np.round(t * 1e9).astype(np.int64)
    poses = (stamps[keep], m.T[keep], preprocessor.matrix_to_quaternion(m.R)[keep])
    # and the wrench at only 150 Hz, slower than the pose
    tw = np.arange(3001) / 150.0
    mw = motion.sample(tw)
    fw, tq = sim.inverse_dynamics(payload_body(), mw, [0, 0, -9.81])
    wrenches = (sim.STAMP_ORIGIN_NS + np.round(tw * 1e9).astype(np.int64), fw, tq)
    est, pre, _ = identify(rec, poses=poses, wrenches=wrenches, chunks=5)
    err = errors(est, payload_body())
    print('jitter + dropout + 150 Hz wrench:', err)
    # a 150 Hz wrench is linearly interpolated between samples 6.7 ms apart: an error of
    # h^2 w^2 / 8 ≈ 1.5e-3 of the signal at the top excitation frequency (2.6 Hz); the
    # 1 kHz bags have 1/44 of it
    assert err['mass'] < 5e-4 and err['com'] < 1e-4 and err['inertia'] < 5e-3


def test_bad_samples_are_counted_and_dropped(clean_recording):
    rec = clean_recording
    pos, quat, st = rec.positions.copy(), rec.quaternions.copy(), rec.pose_stamps.copy()
    pos[100] = np.nan
    quat[200] = 0.0
    st[300] = 0
    force, wst = rec.forces.copy(), rec.wrench_stamps.copy()
    force[5000] = np.inf
    wst = np.insert(wst, 7000, wst[7000])  # a duplicated message
    force = np.insert(force, 7000, force[7000], axis=0)
    torque = np.insert(rec.torques, 7000, rec.torques[7000], axis=0)
    est, pre, _ = identify(rec, poses=(st, pos, quat), wrenches=(wst, force, torque), chunks=4)
    rej = pre.rejected
    assert rej['pose_nonfinite'] == 1 and rej['pose_zero_quaternion'] == 1
    assert rej['pose_zero_stamp'] == 1
    assert rej['wrench_nonfinite'] == 1 and rej['wrench_duplicate'] == 1
    err = errors(est, payload_body())
    assert err['mass'] < 1e-4 and err['inertia'] < 2e-3


def test_out_of_order_within_latency_is_reordered(clean_recording):
    rec = clean_recording
    order = np.arange(rec.pose_stamps.size)
    rng = np.random.default_rng(1)
    # swap neighbours: each message may arrive up to 3 samples (15 ms) late
    for i in rng.choice(order.size - 3, size=300, replace=False):
        order[i], order[i + 3] = order[i + 3], order[i]
    poses = (rec.pose_stamps[order], rec.positions[order], rec.quaternions[order])
    _, pre_late, s_late = identify(rec, PreprocessSettings(latency=0.1), chunks=50, poses=poses)
    _, _, s_ref = identify(rec, PreprocessSettings(latency=0.1), chunks=50)
    assert sum(pre_late.rejected.values()) == 0
    np.testing.assert_allclose(s_late.B, s_ref.B, rtol=1e-12, atol=1e-12 * np.abs(s_ref.B).max())
    # without the latency the late ones are rejected as out of order, the rest is kept
    _, pre0, s0 = identify(rec, PreprocessSettings(latency=0.0), chunks=50, poses=poses)
    assert pre0.rejected['pose_out_of_order'] > 0
    assert s0.count > 0.9 * s_ref.count


def test_settings_validation():
    with pytest.raises(ValueError, match='wrench_frame'):
        PreprocessSettings(wrench_frame='sideways')
    with pytest.raises(ValueError, match='gravity'):
        PreprocessSettings(gravity=(0.0, float('nan'), 1.0))


def test_partition_median_equals_numpy_median():
    rng = np.random.default_rng(12)
    for shape, axis in [((7,), 0), ((8,), 0), ((30, 6), 0), ((5, 6, 7), -1), ((5, 6, 8), -1)]:
        x = rng.normal(size=shape)
        np.testing.assert_array_equal(stats.median(x, axis=axis), np.median(x, axis=axis))
