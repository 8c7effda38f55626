"""The wrench spike gate: steps and rests pass, isolated spikes do not (stages.spikes)."""

from __future__ import annotations

import numpy as np
import pytest

from fayet_ros import sim
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings
from fayet_ros.preprocess.stages import spikes

GRAVITY = (0.0, 0.0, -9.81)
NOISY = sim.Noise(position=1e-4, orientation=1e-3, force=0.2, torque=0.01)
# quantisation: none, 0.01 N / 0.0005 N m (a good F/T sensor), 0.1 N / 0.005 N m (a plate)
QUANTA = {'exact': None, 'fine': (0.01, 0.0005), 'coarse': (0.1, 0.005)}
TOOLS = sim.TOOLS


def _flagged(v: np.ndarray, pieces: int = 1, gate: float = 8.0) -> np.ndarray:
    """Indices of the samples of v (n, 6) that the gate rejects, fed in ``pieces`` calls."""
    g = spikes.SpikeGate(gate, v.shape[1], groups=spikes.WRENCH_GROUPS)
    t = np.arange(v.shape[0], dtype=float)
    cuts = np.linspace(0, v.shape[0], pieces + 1).astype(int)
    pairs = zip(cuts[:-1], cuts[1:], strict=True)
    kept = [g(t[a:b], v[a:b], flush=b == v.shape[0])[0] for a, b in pairs]
    return np.setdiff1d(np.arange(v.shape[0]), np.concatenate(kept).astype(int))


def _stop_and_go(frame: str, quanta: str, rest: float, seed: int) -> sim.Recording:
    motion = sim.stop_and_go(np.random.default_rng(seed), rest_time=rest)
    rec = sim.stop_and_go_experiment(
        gravity=GRAVITY, wrench_frame=frame, rng=np.random.default_rng(seed), motion=motion
    )
    q = QUANTA[quanta]
    return rec if q is None else sim.quantise(rec, force_step=q[0], torque_step=q[1])


def _run(rec: sim.Recording, settings: PreprocessSettings):
    pre = Preprocessor(settings)
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    return [pre.step(), pre.finish()], pre


def _inject(v: np.ndarray, rng: np.random.Generator, n: int, *, force: tuple, pairs: int = 0):
    """Isolated spikes on one random channel each (torques 1/20 of the force size), and
    ``pairs`` spikes right after another one; returns the damaged copy and their indices."""
    v = v.copy()
    idx = np.sort(rng.choice(np.arange(10, v.shape[0] - 10, 8), n, replace=False))
    idx = np.sort(np.concatenate([idx, idx[:pairs] + 1]))
    ch = rng.integers(0, 6, idx.size)
    size = rng.choice([-1.0, 1.0], idx.size) * rng.uniform(*force, idx.size)
    v[idx, ch] += np.where(ch < 3, size, size / 20.0)
    return v, idx


@pytest.mark.parametrize('frame', ['body', 'world'])
@pytest.mark.parametrize('quanta', list(QUANTA))
@pytest.mark.parametrize('rest', [0.5, 3.0])
def test_stop_and_go_loses_no_sample(frame, quanta, rest):
    """Constant readings at rest, then moves with abrupt changes of acceleration: the gate
    keeps every sample, so the output is exactly that without a gate."""
    rec = _stop_and_go(frame, quanta, rest, seed=7)
    on, pre = _run(rec, PreprocessSettings(wrench_frame=frame))
    off, _ = _run(rec, PreprocessSettings(wrench_frame=frame, spike_gate=0.0))
    assert pre.rejected['wrench_spike'] == 0
    for a, b in zip(on, off, strict=True):
        np.testing.assert_array_equal(a.Gamma, b.Gamma)
        np.testing.assert_array_equal(a.stamps, b.stamps)


def _world_axis_stop_and_go(
    frame: str, quanta: str, rest: float, seed: int, body=None
) -> sim.Recording:
    """Turns about world axes (sim.stop_and_go(turns='world')): channels that stay
    exactly constant through a move, others that start moving abruptly from exactly constant
    readings."""
    motion = sim.stop_and_go(np.random.default_rng(seed), rest_time=rest, turns='world')
    rec = sim.stop_and_go_experiment(
        gravity=GRAVITY, wrench_frame=frame, rng=np.random.default_rng(seed), motion=motion,
        body=body,
    )  # fmt: skip
    q = QUANTA[quanta]
    return rec if q is None else sim.quantise(rec, force_step=q[0], torque_step=q[1])


@pytest.mark.parametrize('frame', ['body', 'world'])
@pytest.mark.parametrize('quanta', list(QUANTA))
def test_world_axis_stop_and_go_streamed_loses_no_sample(frame, quanta):
    """Noise-free, as a node receives it: in calls of 1 and 10 samples as well as all at
    once. The readings at rest are exactly constant (MAD 0), and the first move starts
    abruptly before the gate has seen the signal move at all: no sample is a spike."""
    for rest, seed, tool in ((0.5, 7, None), (3.0, 8, TOOLS[6])):  # the payload, the mallet
        rec = _world_axis_stop_and_go(frame, quanta, rest, seed, tool and tool.body)
        v = np.c_[rec.forces, rec.torques]
        for size in (1, 10, v.shape[0]):
            assert _flagged(v, pieces=-(-v.shape[0] // size)).size == 0, (rest, seed, size)
    # through the preprocessor, 10 samples a step: the output is that without a gate (the
    # same samples; to rounding, as the gate hands on the first ones in other chunks)
    outputs, stamps = [], []
    for gate in (8.0, 0.0):
        pre = Preprocessor(PreprocessSettings(wrench_frame=frame, spike_gate=gate))
        out = []
        for a in range(0, rec.pose_stamps.size, 10):
            pre.push_poses(rec.pose_stamps[a : a + 10], rec.positions[a : a + 10],
                           rec.quaternions[a : a + 10])  # fmt: skip
            pre.push_wrenches(rec.wrench_stamps[a : a + 10], rec.forces[a : a + 10],
                              rec.torques[a : a + 10])  # fmt: skip
            out.append(pre.step())
        out.append(pre.finish())
        outputs.append(np.concatenate([o.Gamma for o in out]))
        stamps.append(np.concatenate([o.stamps for o in out]))
        assert pre.rejected['wrench_spike'] == 0
    np.testing.assert_array_equal(*stamps)
    np.testing.assert_allclose(*outputs, rtol=1e-12, atol=1e-12 * np.abs(outputs[1]).max())


@pytest.mark.parametrize('frame', ['body', 'world'])
@pytest.mark.parametrize('quanta', list(QUANTA))
def test_world_axis_stop_and_go_spikes_are_caught_streamed(frame, quanta):
    rec = _world_axis_stop_and_go(frame, quanta, 3.0, seed=8)
    v0 = np.c_[rec.forces, rec.torques]
    # after the first second, so that the gate has seen the signal move (before that no
    # scale of it is known: a spike on the first move is a step to a side that predicts it),
    # and 4 samples or more from a switch of the acceleration (noise-free, a spike right
    # before one leaves neither side of the samples between them a clean prediction)
    v, idx = _inject(v0[150:], np.random.default_rng(3), 20, force=(3.0, 50.0), pairs=5)
    idx += 150
    switch = np.flatnonzero(np.abs(np.diff(v0, 2, axis=0)).max(axis=1) > 1e-3) + 1
    far = np.abs(idx[:, None] - switch[None]).min(axis=1) > 3
    v = np.concatenate([v0[:150], v[:, :]])
    v[idx[~far]] = v0[idx[~far]]
    for pieces in (1, 7, v.shape[0] // 10):
        np.testing.assert_array_equal(_flagged(v, pieces=pieces), idx[far])


@pytest.mark.parametrize('frame', ['body', 'world'])
@pytest.mark.parametrize('quanta', list(QUANTA))
def test_stop_and_go_spikes_are_caught(frame, quanta):
    # 3..50 N (0.15..2.5 N m): above the floors, 10 % of the spread (1 N and 0.08 N m in body
    # axes) and 2 resolution steps (0.2 N coarse); 5 of them with a second spike right after
    rec = _stop_and_go(frame, quanta, 3.0, seed=8)
    v0 = np.c_[rec.forces, rec.torques]
    v, idx = _inject(v0, np.random.default_rng(3), 20, force=(3.0, 50.0), pairs=5)
    np.testing.assert_array_equal(_flagged(v), idx)
    np.testing.assert_array_equal(_flagged(v, pieces=7), idx)  # and streamed
    assert _flagged(v0).size == 0


@pytest.mark.parametrize('frame', ['body', 'world'])
@pytest.mark.parametrize('quanta', ['exact', 'coarse'])
def test_smeared_steps_pass(frame, quanta):
    """A sensor's anti-aliasing filter smears each step of the wrench over a few samples: the
    samples on the way from one level to the other are no spikes."""
    rec = _stop_and_go(frame, 'exact', 3.0, seed=7)
    v = np.c_[rec.forces, rec.torques]
    taps = np.array([0.2, 0.5, 0.3])  # a short low-pass (causal, unit gain)
    v = np.stack([np.convolve(v[:, c], taps)[: v.shape[0]] for c in range(6)], axis=1)[2:]
    if QUANTA[quanta] is not None:
        fq, tq = QUANTA[quanta]
        v = np.round(v / np.array([fq] * 3 + [tq] * 3)) * np.array([fq] * 3 + [tq] * 3)
    assert _flagged(v).size == 0
    w, idx = _inject(v, np.random.default_rng(4), 20, force=(3.0, 50.0), pairs=3)
    np.testing.assert_array_equal(_flagged(w), idx)


def test_steps_pass_and_spikes_do_not():
    """Piecewise-constant readings (a trapezoidal profile's force in world axes), a step
    with a trend into it, quantised: nothing is a spike; a lone sample off the level is."""
    t = np.arange(400)
    level = np.select([t < 100, t < 160, t < 250, t < 310], [0.0, 0.37, 0.0, -0.37], 0.0)
    trend = np.where((t >= 160) & (t < 250), 0.014 * (t - 160), 0.0)  # ends in a step down
    v = np.stack(
        [
            level,
            level + trend,
            0.05 * np.round((level + trend) / 0.05),
            -19.62 + level,
            np.zeros(400),
            1e-3 * np.sign(level),
        ],
        axis=1,
    )
    assert _flagged(v).size == 0
    # the old gate (a symmetric Hampel filter) took the samples next to each step
    old = np.flatnonzero(np.abs(v - _median_of_six_neighbours(v)).max(axis=1) > 1e-12)
    assert old.size >= 8
    w = v.copy()
    w[200, 1] += 0.3  # in the plateau that carries the trend
    w[130, 2] -= 0.3  # 6 resolution steps
    # a channel that only moves in steps of 0.37 has that resolution: T = 0.74, and a side
    # explains a sample to within T / 2 + 0.74, so a spike there must exceed 1.11
    w[50, 3] -= 1.5
    np.testing.assert_array_equal(_flagged(w), [50, 130, 200])


def _median_of_six_neighbours(v):
    p = np.pad(v, ((3, 3), (0, 0)), mode='edge')
    n = v.shape[0]
    return np.median(np.stack([p[o : o + n] for o in (0, 1, 2, 4, 5, 6)]), axis=0)


def test_spikes_on_a_constant_reading_are_caught():
    """At rest, noise-free: spikes, some to the same value (a saturating glitch), one at the
    very start; the spikes' own steps do not pass for the resolution."""
    v = np.full((300, 6), -19.62)
    idx = [0, 40, 90, 91, 150, 200, 250]
    v[idx, 2] = 100.0  # saturated
    v[120, 4] = -19.0
    np.testing.assert_array_equal(_flagged(v), np.sort(idx + [120]))
    np.testing.assert_array_equal(_flagged(v, pieces=4), np.sort(idx + [120]))


def test_noisy_data_keeps_its_sensitivity():
    rng = np.random.default_rng(11)
    sigma = np.array([0.2, 0.2, 0.2, 0.01, 0.01, 0.01])
    # white noise on a slow sine of 10 sigma: the threshold is the noise's, not the floors'
    v0 = (rng.normal(size=(30000, 6)) + 10 * np.sin(np.arange(30000) / 400.0)[:, None]) * sigma
    v, idx = _inject(v0, rng, 300, force=(3.0, 40.0))  # 15..200 sigma
    # in 3 calls, and in calls of 10 samples as a node makes them (the scale from the
    # samples of several calls: the first ones wait for enough of them)
    for pieces in (3, 3000):
        assert _flagged(v0, pieces=pieces).size == 0  # no false alarm at 8 sigma in 180 000
        np.testing.assert_array_equal(_flagged(v, pieces=pieces), idx)
    # the scale is the robust sigma of d = v - (b + a) / 2: 1.107 sigma for white noise
    g = spikes.SpikeGate(8.0, 6)
    g(np.arange(30000.0), v0, flush=True)
    np.testing.assert_allclose(g.threshold / (8 * sigma), 1.107, rtol=0.03)


def test_resolution_and_ends():
    rng = np.random.default_rng(2)
    v = 0.05 * np.round(rng.normal(size=(500, 6)).cumsum(0) / 0.05)  # a quantised walk
    g = spikes.SpikeGate(8.0, 6)
    g(np.arange(500.0), v, flush=True)
    np.testing.assert_allclose(g.resolution, 0.05, rtol=1e-9)
    assert np.all(g.threshold >= spikes.QUANTA * 0.05 - 1e-12)
    # the first and the last sample are judged by their one side
    flat = np.zeros((50, 6))
    flat[0, 2], flat[-1, 4] = 5.0, -5.0
    np.testing.assert_array_equal(_flagged(flat), [0, 49])


def test_damaged_bag_streams_lose_exactly_their_spikes():
    """scripts/make_bags.py's payload_damaged: 40 spikes injected, one on a sample that is
    also made non-finite (rejected as such), so 39 reach the gate; it rejects those 39 and no
    other sample (the Hampel filter before it also took 2 good samples at the edge of the
    0.3 s wrench dropout)."""
    rec = sim.payload_experiment(gravity=GRAVITY, noise=NOISY, rng=np.random.default_rng(1))
    d = sim.damage(rec, np.random.default_rng(5))
    pre = Preprocessor()
    pre.push_poses(d.pose_stamps, d.positions, d.quaternions)
    pre.push_wrenches(d.wrench_stamps, d.forces, d.torques)
    pre.finish()
    # the spike samples that reach the gate: valid, first of their stamp, off the clean value
    v = np.c_[d.forces, d.torques]
    ok = (d.wrench_stamps > 0) & np.isfinite(v).all(axis=1)
    stamps, first = np.unique(d.wrench_stamps[ok], return_index=True)
    clean = np.c_[rec.forces, rec.torques][np.searchsorted(rec.wrench_stamps, stamps)]
    off = np.abs(v[ok][first] - clean) > np.array([1.0, 1.0, 1.0, 0.05, 0.05, 0.05])
    assert d.injected['wrench_spike'] == 40 and off.any(axis=1).sum() == 39
    assert pre.rejected['wrench_spike'] == 39
