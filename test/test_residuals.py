"""Contacts, payload changes and the compensated wrench (fayet_ros.core.fit through the
pipeline), against the injected truth of the simulator."""

from __future__ import annotations

from dataclasses import replace
import json

import numpy as np
import pytest
from support import GRAVITY, NOISY, errors, payload_recording, run_cli

from fayet_ros import sim
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.offline import OFFLINE, identify_bag
from fayet_ros.pipeline.recordings import write_recording
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.preprocess.noise import NoiseMeter

NS = 1_000_000_000


def _bag(tmp_path, rec, name='bag'):
    path = str(tmp_path / name)
    write_recording(rec, path)
    return path


def test_the_noise_meter_reads_the_noise_of_a_moving_body():
    rec = payload_recording(seed=4, duration=10.0, noise=NOISY)
    meter = NoiseMeter()
    meter.add_poses(rec.pose_stamps, np.concatenate([rec.positions, rec.quaternions], 1))
    meter.add_wrenches(rec.wrench_stamps, np.concatenate([rec.forces, rec.torques], 1))
    lv = meter.levels
    np.testing.assert_allclose(
        [lv.position, lv.orientation, lv.force, lv.torque],
        [NOISY.position, NOISY.orientation, NOISY.force, NOISY.torque],
        rtol=0.05,
    )
    assert abs(lv.pose_rate - 200) < 1e-6 and abs(lv.wrench_rate - 1000) < 1e-6


def test_the_noise_meter_reads_chunks_in_any_order_as_in_stamp_order():
    # chunks in stamp order are read as they are, others sorted first: the same levels,
    # to the last bit, as the sorted chunk gives
    rec = payload_recording(seed=4, duration=10.0, noise=NOISY)
    poses = np.concatenate([rec.positions, rec.quaternions], 1)
    wrenches = np.concatenate([rec.forces, rec.torques], 1)
    shuffle = np.random.default_rng(2).permutation
    p, w = shuffle(rec.pose_stamps.size), shuffle(rec.wrench_stamps.size)
    ordered, shuffled = NoiseMeter(), NoiseMeter()
    ordered.add_poses(rec.pose_stamps, poses)
    ordered.add_wrenches(rec.wrench_stamps, wrenches)
    shuffled.add_poses(rec.pose_stamps[p], poses[p])
    shuffled.add_wrenches(rec.wrench_stamps[w], wrenches[w])
    assert ordered.levels == shuffled.levels
    assert ordered.levels.force > 0 and ordered.levels.position > 0


@pytest.fixture(scope='module')
def pushed():
    rec = payload_recording(seed=21, duration=30.0, noise=NOISY)
    contacts = sim.pushes(30.0, np.random.default_rng(3))
    return rec, contacts, sim.with_contacts(rec, contacts)


def test_three_pushes_are_screened_out(tmp_path, pushed):
    rec, contacts, with_pushes = pushed
    path = _bag(tmp_path, with_pushes)
    res = identify_bag(path, OFFLINE)
    e = errors(res.parameters, rec.truth)
    assert e['mass'] <= 1e-3 and e['com'] <= 5e-4 and e['inertia'] <= 1e-2, e
    assert res.estimate.fit.ok
    # each push (1.5 s at 200 Hz) and the filter's span around it
    n = res.rejected.get('contact', 0)
    assert 3 * 1.5 * 200 <= n <= 3 * 3.0 * 200, res.rejected
    # without the screening the pushes are in the sums: the fit says so
    unscreened = identify_bag(path, replace(OFFLINE, screen=False))
    assert not unscreened.estimate.fit.ok
    assert 'contact' not in unscreened.rejected


def test_pushes_on_a_sensor_that_reports_the_reaction_are_screened_too(tmp_path, pushed):
    # the sign is decided at the first reference already, so the screening starts as early
    rec, _, with_pushes = pushed
    res = identify_bag(
        _bag(tmp_path, sim.measured(with_pushes, sim.Sensor(reaction=True))), OFFLINE
    )
    assert res.estimate.wrench_sign == -1 and res.estimate.fit.ok
    assert res.rejected.get('contact', 0) >= 3 * 1.5 * 200, res.rejected
    e = errors(res.parameters, rec.truth)
    assert e['mass'] <= 1e-3 and e['com'] <= 5e-4 and e['inertia'] <= 1e-2, e


def _switched(seed=5, duration=60.0, at=30.0):
    second = sim.payload_body_plus()
    rec = sim.payload_experiment(
        duration=duration, gravity=GRAVITY, noise=NOISY, rng=np.random.default_rng(seed),
        switch=(at, second),
    )  # fmt: skip
    return rec, second


def test_a_payload_change_splits_the_segments(tmp_path):
    rec, second = _switched()
    path = _bag(tmp_path, rec)
    out = run_cli('fayet_identify', path, '--json', '--segments')
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    segments = res['segments']
    assert len(segments) == 2, segments
    t0 = rec.pose_stamps[0] / NS
    found = segments[0]['end'] - t0
    assert 30.0 <= found <= 31.0, found  # found within 1 s of the change
    assert segments[1]['start'] == segments[0]['end']
    from fayet_ros.core.inertia import InertialParameters

    for seg, truth in zip(segments, (rec.truth, second), strict=True):
        p = InertialParameters(seg['mass'], np.array(seg['com']), np.array(seg['inertia']))
        e = errors(p, truth)
        assert e['mass'] <= 5e-3 and e['com'] <= 2e-3 and e['inertia'] <= 5e-2, e
    assert res['mass'] == segments[-1]['mass']  # the top level is the last segment
    assert res['events']['payload_change'] == 1
    # without --segments the change is said, and the mixture does not fit
    out = run_cli('fayet_identify', path, '--json')
    assert out.returncode == 3, out.stderr  # printed, and not to be used
    res = json.loads(out.stdout)
    assert 'segments' not in res
    assert not res['fit']['ok'] and 'change' in res['fit']['causes']
    assert 'the payload changed at' in out.stderr


@pytest.mark.slow
def test_no_change_and_no_contact_in_ten_minutes(tmp_path):
    rec = payload_recording(seed=31, duration=600.0, noise=NOISY)
    res = identify_bag(_bag(tmp_path, rec), replace(OFFLINE, on_change='reset'))
    assert 'payload_change' not in res.events and 'contact' not in res.rejected
    assert len(res.segments) == 1 and res.estimate.fit.ok


def test_the_contact_wrench_is_the_injected_one(pushed):
    rec, contacts, with_pushes = pushed
    ident = Identifier(PipelineSettings(window=1.0))
    ident.keep_recent = True
    t0 = with_pushes.wrench_stamps[0]
    step = NS // 10
    pose_at, wrench_at = 0, 0
    got, want = [], []
    queue = np.zeros(0, np.int64)
    for end in range(int(with_pushes.pose_stamps[0]) + step, int(rec.pose_stamps[-1]), step):
        p1 = int(np.searchsorted(with_pushes.pose_stamps, end))
        w1 = int(np.searchsorted(with_pushes.wrench_stamps, end))
        ident.push(
            PoseBatch(with_pushes.pose_stamps[pose_at:p1], with_pushes.positions[pose_at:p1],
                      with_pushes.quaternions[pose_at:p1]),
            WrenchBatch(with_pushes.wrench_stamps[wrench_at:w1], with_pushes.forces[wrench_at:w1],
                        with_pushes.torques[wrench_at:w1]),
        )  # fmt: skip
        queue = np.concatenate([queue, np.arange(wrench_at, w1)])
        pose_at, wrench_at = p1, w1
        contact = ident.contact_wrench(with_pushes.wrench_stamps[queue])
        if contact is None:
            continue
        ready = np.all(np.isfinite(contact), axis=1)
        idx = queue[ready]
        got.append(contact[ready])
        t = (with_pushes.wrench_stamps[idx] - t0) / NS
        F, M = sim.contact_wrench_at(contacts, t)
        want.append(np.concatenate([F, M], 1))
        # the rows not ready yet wait; the first ones were before any estimate
        queue = queue[~ready]
    err = np.concatenate(got) - np.concatenate(want)
    assert len(err) > 20 * 1000  # most of the 30 s
    rms_force = np.sqrt(np.mean(err[:, :3] ** 2))
    rms_torque = np.sqrt(np.mean(err[:, 3:] ** 2))
    assert rms_force <= 2 * NOISY.force and rms_torque <= 2 * NOISY.torque, (rms_force, rms_torque)


def _push_all(ident, rec, start=0.0, stop=None, step=0.1):
    t0 = int(rec.pose_stamps[0])
    lo = t0 + int(start * NS)
    hi = int(rec.pose_stamps[-1]) + 1 if stop is None else t0 + int(stop * NS)
    for a in range(lo, hi, int(step * NS)):
        b = min(a + int(step * NS), hi)
        p = (rec.pose_stamps >= a) & (rec.pose_stamps < b)
        w = (rec.wrench_stamps >= a) & (rec.wrench_stamps < b)
        ident.push(
            PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]),
            WrenchBatch(rec.wrench_stamps[w], rec.forces[w], rec.torques[w]),
        )


def test_a_reset_forgets_the_screening_body_too():
    # ~/reset for a tool change: the new payload is not screened against the old one
    first = payload_recording(seed=41, duration=15.0, noise=NOISY)
    second = sim.payload_body_plus()
    rec = sim.payload_experiment(
        duration=30.0, gravity=GRAVITY, noise=NOISY, rng=np.random.default_rng(42),
        switch=(0.001, second),
    )  # fmt: skip
    ident = Identifier(PipelineSettings(window=1.0))
    _push_all(ident, first)
    assert ident.estimate is not None and ident.monitor.active
    ident.reset()
    assert not ident.monitor.active
    _push_all(ident, rec, start=1.0)
    ident.flush()
    assert 'contact' not in ident.rejected and 'payload_change' not in ident.events
    e = errors(ident.estimate.parameters, second)
    assert e['mass'] <= 2e-3 and e['com'] <= 1e-3 and e['inertia'] <= 2e-2, e


def test_the_measured_gravity_ignores_a_force_no_sensor_measures():
    # a bit flipped in a recorded force's exponent (1e300 N) neither overflows the mean
    # force (a RuntimeWarning on the user's terminal) nor turns the measured gravity
    from fayet_ros.core.gravity import ForceMean

    n = 400
    stamps = np.arange(n, dtype=np.int64) * 5_000_000
    poses = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (n, 1))
    wrenches = np.tile([0.0, 0.0, 19.62, 0.0, 0.0, 0.0], (n, 1))  # 2 kg at rest, z up
    wrenches[7, 2] = wrenches[9, 0] = 1e300
    mean = ForceMean()
    with np.errstate(all='raise'):
        mean.add(stamps, poses, stamps, wrenches, world=False)
        mean.add(stamps, poses, stamps, wrenches, world=True)
        np.testing.assert_allclose(mean.gravity(9.81, 1.0), [0.0, 0.0, -9.81], atol=1e-12)


def test_offline_the_reference_is_renewed_as_the_data_grow(tmp_path, monkeypatch):
    # pushes up to 54 s: the later ones are screened at a reference renewed by the data's
    # growth, not every REFERENCE_PERIOD; the decisions are those of the renewal by the clock
    from fayet_ros.pipeline import screen

    rec = payload_recording(seed=22, duration=60.0, noise=NOISY)
    contacts = sim.pushes(60.0, np.random.default_rng(4))
    path = _bag(tmp_path, sim.with_contacts(rec, contacts))
    renewed: list[float] = []
    refresh = screen.Screening._refresh_reference

    def counted(self):
        refresh(self)
        renewed.append(self.estimator.sums.duration)

    monkeypatch.setattr(screen.Screening, '_refresh_reference', counted)
    res = identify_bag(path, OFFLINE)
    grown = [d for d in renewed if d > 20.0]
    assert len(grown) >= 3, renewed
    for before, after in zip(grown[:-1], grown[1:], strict=True):
        assert after >= (1.0 + screen.REFERENCE_GROWTH) * before, renewed
    by_growth = len(renewed)
    renewed.clear()
    monkeypatch.setattr(screen, 'REFERENCE_GROWTH', 0.0)  # every period: the clock's path
    by_clock = identify_bag(path, OFFLINE)
    assert len(renewed) >= 25 > by_growth + 5, (len(renewed), by_growth)
    assert res.rejected == by_clock.rejected and res.rejected.get('contact', 0) >= 3 * 1.5 * 200
    assert res.events == by_clock.events and res.estimate.fit.ok
    np.testing.assert_allclose(res.estimate.Z, by_clock.estimate.Z, rtol=1e-12, atol=0)
