"""Gaps in the streams' header stamps (issue 17 item 6): messages that never came are counted
as ``pose_gap`` / ``wrench_gap`` with the seconds missing, offline and live, once whatever the
chunking, and a stream missing more than 1 % of its messages is a warning."""

from __future__ import annotations

from dataclasses import dataclass, replace
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import BAGS, NOISY, NS, payload_recording, run_cli

from fayet_ros import bag, sim
from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.preprocess.preprocessor import Preprocessor

POSE_H, WRENCH_H = 0.005, 0.001  # the simulator's 200 Hz poses and 1 kHz wrenches [s]
MISSING = 'messages missing'  # in the warning's line


def runs_of(dropped: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive True in ``dropped``."""
    edges = np.diff(np.concatenate([[0], dropped.astype(np.int8), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@dataclass(frozen=True)
class Holes:
    """A recording with messages taken out, and what a gap counter must find in it."""

    rec: sim.Recording
    keep_pose: np.ndarray
    keep_wrench: np.ndarray
    wrench_log: np.ndarray  # log times of the kept wrenches (some late: out of order)
    nan_wrenches: int

    def expected(self, stream: str) -> dict[str, Any]:
        """count, missing, seconds of the runs of two or more messages taken out (one
        message missing is an interval of 2 nominal ones: no gap); expected messages."""
        keep, h = (self.keep_pose, POSE_H) if stream == 'pose' else (self.keep_wrench, WRENCH_H)
        runs = runs_of(~keep)
        gaps = runs[runs >= 2]
        missing = int(gaps.sum())
        return {
            'count': int(gaps.size),
            'missing': missing,
            'seconds': missing * h,
            'expected': int(keep.sum()) + missing,
        }


def holes_recording() -> Holes:
    """30 s of the noisy payload: every wrench in [5 s, 6 s) taken out (3.3 % of them), 3 %
    of the poses dropped at random (runs of two and more are gaps: 0.1 % of the poses), two
    neighbouring wrenches made NaN (rejected, not missing), every 97th wrench logged 150 ms
    late (out of order in the bag)."""
    rec = payload_recording(duration=30.0, noise=NOISY, seed=2)
    t0 = rec.pose_stamps[0]
    tw = (rec.wrench_stamps - t0) / NS
    keep_wrench = ~((tw >= 5.0) & (tw < 6.0))
    rng = np.random.default_rng(11)
    keep_pose = rng.random(rec.pose_stamps.size) >= 0.03
    keep_pose[:20] = keep_pose[-20:] = True
    forces = rec.forces.copy()
    nan_at = int(np.searchsorted(tw, 8.0))
    forces[nan_at : nan_at + 2, 1] = np.nan
    rec = sim.Recording(
        rec.pose_stamps, rec.positions, rec.quaternions, rec.wrench_stamps, forces,
        rec.torques, rec.wrench_frame, rec.truth,
    )  # fmt: skip
    log = rec.wrench_stamps[keep_wrench].copy()
    log[::97] += 150_000_000
    return Holes(rec, keep_pose, keep_wrench, log, 2)


def write_holes(h: Holes, path: Path) -> Path:
    rec, p, w = h.rec, h.keep_pose, h.keep_wrench
    truth = rec.truth
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p], 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps[w], rec.forces[w], rec.torques[w], 'body'),
        inertia=bag.InertiaRecord(
            int(rec.pose_stamps[0]), 'body', truth.mass, truth.com, truth.inertia
        ),
        log_times=(rec.pose_stamps[p], h.wrench_log),
    )
    return path


@pytest.fixture(scope='module')
def holes() -> Holes:
    return holes_recording()


@pytest.fixture(scope='module')
def holes_bag(holes: Holes, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_holes(holes, tmp_path_factory.mktemp('gaps') / 'holes')


def assert_gaps(got: dict[str, Any], want: dict[str, Any], what: str) -> None:
    assert got['count'] == want['count'], (what, got, want)
    assert got['missing'] == want['missing'], (what, got, want)
    assert got['expected'] == want['expected'], (what, got, want)
    assert got['seconds'] == pytest.approx(want['seconds'], abs=1e-9), (what, got, want)
    assert got['fraction'] == pytest.approx(want['missing'] / want['expected'], rel=1e-12)


# ---------------------------------------------------------------------------- offline


def test_a_bag_with_holes_gives_the_exact_counts_and_warns(holes: Holes, holes_bag: Path):
    pose, wrench = holes.expected('pose'), holes.expected('wrench')
    # the draw has gaps of poses (runs of two or more) and single ones, below 1 % missing
    assert pose['count'] >= 2 and (~holes.keep_pose).sum() > 3 * pose['missing']
    assert pose['missing'] / pose['expected'] < 0.01
    assert wrench == {'count': 1, 'missing': 1000, 'seconds': pytest.approx(1.0),
                      'expected': 30000}  # fmt: skip
    proc = run_cli('fayet_identify', str(holes_bag), '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert_gaps(out['gaps']['pose'], pose, 'pose')
    assert_gaps(out['gaps']['wrench'], wrench, 'wrench')
    assert out['gaps']['pose']['interval'] == pytest.approx(POSE_H)
    assert out['gaps']['wrench']['interval'] == pytest.approx(WRENCH_H)
    rej = out['rejected_by_cause']
    assert rej['pose_gap'] == pose['missing'] and rej['wrench_gap'] == 1000
    assert rej['wrench_nonfinite'] == holes.nan_wrenches  # rejected, and not missing
    assert 'wrench_out_of_order' not in rej  # the late ones were put back in order
    assert out['rejected'] == sum(rej.values())
    # the wrench (3.3 % missing) warns, on stderr and in the JSON; the poses (0.1 %) do not
    warnings = [x for x in proc.stderr.splitlines() if x.startswith('warning:')]
    missing = [x for x in warnings if MISSING in x]
    assert len(missing) == 1 and '1000 of 30000 wrench messages missing (3.3 %)' in missing[0]
    assert '1.000 s without data' in missing[0], missing
    assert out['gaps']['wrench']['warning'] == missing[0][len('warning: ') :]
    assert out['gaps']['pose']['warning'] is None
    # a stream with holes is no misfit: the fit neither fails nor warns for it
    assert out['fit']['ok'] and out['fit']['warnings'] == [], out['fit']
    # the table says it too
    table = run_cli('fayet_identify', str(holes_bag))
    assert table.returncode == 0, table.stderr
    (line,) = [x for x in table.stdout.splitlines() if x.startswith('gaps')]
    assert 'wrench 1 (1000 missing of 30000, 3.33 %, 1.000 s)' in line, line
    assert f'pose {pose["count"]} ({pose["missing"]} missing of {pose["expected"]}' in line


@pytest.mark.parametrize(
    'name, args',
    [('payload_clean', ()), ('payload_noisy', ()), ('payload_world_noisy', ('--wrench-frame',
     'world')), ('arm_noisy', ('--joint-states', '/joint_states'))],
)  # fmt: skip
def test_a_bundled_bag_has_no_gaps_and_no_warning(name: str, args: tuple[str, ...]) -> None:
    proc = run_cli('fayet_identify', str(BAGS / name), '--json', *args)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for stream in ('pose', 'wrench'):
        g = out['gaps'][stream]
        assert (g['count'], g['missing'], g['seconds'], g['fraction']) == (0, 0, 0.0, 0.0), g
        assert g['warning'] is None
        assert g['expected'] == out['messages'][stream]
        assert f'{stream}_gap' not in out['rejected_by_cause']
    assert MISSING not in proc.stderr
    table = run_cli('fayet_identify', str(BAGS / name), *args)
    assert not [x for x in table.stdout.splitlines() if x.startswith('gaps')]


def test_the_damaged_bag_has_its_two_dropouts_and_the_jump_back_is_none() -> None:
    # sim.damage: no poses in (12.0, 12.4) s, no wrenches in (20.0, 20.3) s; its first
    # 3 s replayed after the end (a jump back); zero stamps, NaNs, late and duplicated
    # messages, which are rejected or put in order, not missing
    proc = run_cli('fayet_identify', str(BAGS / 'payload_damaged'), '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    pose, wrench = out['gaps']['pose'], out['gaps']['wrench']
    assert (pose['count'], pose['missing']) == (1, 79)  # 12.005 .. 12.395 s
    assert pose['seconds'] == pytest.approx(0.395, abs=1e-9)
    assert (wrench['count'], wrench['missing']) == (1, 300)  # 20.00037 .. 20.29937 s
    assert wrench['seconds'] == pytest.approx(0.300, abs=1e-9)
    assert out['events']['time_jump_back'] == 1
    # 30 s + the 3 s replayed, less the zero stamps: every slot of the stamps is accounted for
    assert pose['expected'] == 6001 + 600 - 10 and wrench['expected'] == 30000 + 3000 - 30
    # the pose dropout is more than 1 % of the poses: a warning; the wrench's 0.91 % is not
    lines = [x for x in proc.stderr.splitlines() if MISSING in x]
    assert len(lines) == 1 and ' pose messages missing (1.2 %)' in lines[0], lines
    assert lines[0] == f'warning: {pose["warning"]}' and wrench['warning'] is None


# ---------------------------------------------------------------------------- the pipeline


def _identify(
    holes: Holes,
    *,
    window: float | None,
    chunks: int = 1,
    seed: int = 0,
    shuffle: bool = False,
) -> Identifier:
    """The holes recording through an Identifier, in ``chunks`` pieces of random sizes (the
    wrenches in log order when ``shuffle``, else in stamp order); flushed."""
    rec, p, w = holes.rec, holes.keep_pose, holes.keep_wrench
    ps, pp, pq = rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]
    ws, wf, wt = rec.wrench_stamps[w], rec.forces[w], rec.torques[w]
    if shuffle:
        order = np.argsort(holes.wrench_log, kind='stable')
        ws, wf, wt = ws[order], wf[order], wt[order]
    ident = Identifier(PipelineSettings(window=window))
    rng = np.random.default_rng(seed)
    cut_p = np.sort(rng.choice(np.arange(1, ps.size), chunks - 1, replace=False))
    cut_w = np.searchsorted(ws if not shuffle else np.sort(holes.wrench_log), ps[cut_p])
    for a, b, c, d in zip(
        [0, *cut_p], [*cut_p, ps.size], [0, *cut_w], [*cut_w, ws.size], strict=True
    ):
        ident.push(PoseBatch(ps[a:b], pp[a:b], pq[a:b]), WrenchBatch(ws[c:d], wf[c:d], wt[c:d]))
    ident.flush()
    return ident


def test_a_gap_is_counted_once_whatever_the_chunks_windows_and_order(holes: Holes) -> None:
    whole = _identify(holes, window=None)
    for stream in ('pose', 'wrench'):
        want = holes.expected(stream)
        g = whole.gaps[stream]
        assert (g.count, g.missing, g.expected) == (want['count'], want['missing'],
                                                    want['expected'])  # fmt: skip
    # windows of 1 s, chunks cut anywhere (inside the gaps too), wrenches in log order
    for seed, chunks in [(1, 7), (2, 60), (3, 400)]:
        ident = _identify(holes, window=1.0, chunks=chunks, seed=seed, shuffle=True)
        assert ident.gaps == whole.gaps, (seed, chunks)
        assert ident.rejected['wrench_gap'] == 1000


def test_a_gap_across_a_flush_counts_once_and_a_flush_is_no_gap() -> None:
    rec = payload_recording(duration=8.0, noise=NOISY, seed=3)
    t0 = rec.pose_stamps[0]
    tp, tw = (rec.pose_stamps - t0) / NS, (rec.wrench_stamps - t0) / NS
    keep = ~((tp > 3.0) & (tp < 3.2))  # 39 poses: 3.005 .. 3.195 s
    ident = Identifier(PipelineSettings(window=1.0))
    # flushed inside the pose gap (3.1 s), in unbroken data (5 s), at the end; then the
    # first 2 s again after the last flush (a stream that starts over below its stamps)
    pieces = [(0.0, 3.1), (3.1, 5.0), (5.0, 9.0), (0.0, 2.0)]
    for lo, hi in pieces:
        p = keep & (tp >= lo) & (tp < hi)
        w = (tw >= lo) & (tw < hi)
        ident.push(
            PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]),
            WrenchBatch(rec.wrench_stamps[w], rec.forces[w], rec.torques[w]),
        )
        ident.flush()
    assert ident.flushes == len(pieces)
    pose, wrench = ident.gaps['pose'], ident.gaps['wrench']
    assert (pose.count, pose.missing) == (1, 39)
    assert pose.seconds == pytest.approx(0.195, abs=1e-9)
    assert (wrench.count, wrench.missing) == (0, 0)
    assert ident.rejected['pose_gap'] == 39 and 'wrench_gap' not in ident.rejected
    # a reset forgets them
    ident.reset()
    assert ident.gaps['pose'].missing == 0 and 'pose_gap' not in ident.rejected


def test_a_jump_back_is_no_gap() -> None:
    # a looped recording: 6 s, then its first 3 s again with their stamps, in one stream
    rec = payload_recording(duration=6.0, noise=NOISY, seed=4)
    loop_p = rec.pose_stamps < rec.pose_stamps[0] + 3 * NS
    loop_w = rec.wrench_stamps < rec.pose_stamps[0] + 3 * NS
    ident = Identifier(PipelineSettings(window=1.0))
    for p, w in [(slice(None), slice(None)), (loop_p, loop_w)]:
        ident.push(
            PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]),
            WrenchBatch(rec.wrench_stamps[w], rec.forces[w], rec.torques[w]),
        )
    ident.flush()
    assert ident.events['time_jump_back'] == 1
    for g in ident.gaps.values():
        assert (g.count, g.missing) == (0, 0), g
    assert ident.gaps['pose'].expected == rec.pose_stamps.size + int(loop_p.sum())


def test_messages_rejected_for_their_values_are_not_missing() -> None:
    rec = payload_recording(duration=4.0, noise=NOISY, seed=5)
    i = 300  # two neighbouring poses
    bad = rec.positions.copy()
    bad[i : i + 2, 0] = np.nan
    ident = Identifier(PipelineSettings(window=None))
    ident.push(
        PoseBatch(rec.pose_stamps, bad, rec.quaternions),
        WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
    )
    ident.flush()
    assert ident.rejected['pose_nonfinite'] == 2
    assert ident.gaps['pose'].missing == 0 and ident.gaps['pose'].expected == rec.pose_stamps.size
    # the same two taken out: a gap of 2
    keep = np.ones(rec.pose_stamps.size, bool)
    keep[i : i + 2] = False
    ident = Identifier(PipelineSettings(window=None))
    ident.push(
        PoseBatch(rec.pose_stamps[keep], rec.positions[keep], rec.quaternions[keep]),
        WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
    )
    ident.flush()
    assert (ident.gaps['pose'].count, ident.gaps['pose'].missing) == (1, 2)


def test_the_pose_stage_and_the_gaps_agree() -> None:
    from fayet_ros.preprocess.stages.gaps import GAP_PERIODS

    # holes of 1, 2, 3, 12 and 30 poses: the pose stage fills 1 or 2 (an interval up to 3.5
    # h), splits at 12 and 30 (an interval above max_gap, 50 ms); every hole of two and more
    # is a gap, so every dropout is one
    rec = payload_recording(duration=6.0, noise=NOISY, seed=6)
    n = rec.pose_stamps.size
    keep = np.ones(n, bool)
    sizes = (1, 2, 3, 12, 30)
    for k, at in zip(sizes, (100, 300, 500, 700, 900), strict=True):
        keep[at : at + k] = False
    pre = Preprocessor()
    pre.push_poses(rec.pose_stamps[keep], rec.positions[keep], rec.quaternions[keep])
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    pre.finish()
    assert pre.events['pose_interpolated'] == 1 + 2
    g = pre.gaps['pose'].gaps
    assert (g.count, g.missing) == (4, 2 + 3 + 12 + 30)
    assert g.seconds == pytest.approx((2 + 3 + 12 + 30) * POSE_H, abs=1e-9)
    dt = np.diff(rec.pose_stamps[keep]) / NS
    dropouts = int((dt > pre.settings.max_gap).sum())
    assert dropouts == 2 and g.count == int((dt > GAP_PERIODS * POSE_H).sum())


def test_a_clock_offset_put_on_the_stamps_live_is_no_gap() -> None:
    # wrench stamps 4 ms early: once identified, the node's pipeline adds +4 ms to them and
    # starts the sums again; the wrench stream's stamps step forward 4 ms there
    rec = payload_recording(duration=24.0, noise=NOISY, seed=7)
    early = rec.wrench_stamps - 4_000_000
    ident = Identifier(
        PipelineSettings(window=1.0, estimator=EstimatorSettings(bias=True, lag=True))
    )
    step = NS // 10
    t0 = int(rec.pose_stamps[0])
    for lo in range(t0, int(rec.pose_stamps[-1]) + step, step):
        p = (rec.pose_stamps >= lo) & (rec.pose_stamps < lo + step)
        w = (early >= lo) & (early < lo + step)
        ident.push(
            PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]),
            WrenchBatch(early[w], rec.forces[w], rec.torques[w]),
        )
    ident.flush()
    assert ident.events['clock_offset_applied'] == 1
    assert ident.settings.time_offset == pytest.approx(0.004, abs=2e-4)
    for g in ident.gaps.values():
        assert (g.count, g.missing) == (0, 0), g


def test_the_counter_takes_its_interval_from_the_stream() -> None:
    from fayet_ros.preprocess.stages.gaps import GapCounter

    # jittered stamps at 1 kHz (±0.2 ms): no gap; 2 missing: a gap of 2; 1 missing: none
    rng = np.random.default_rng(8)
    t = np.arange(2000) * 1_000_000 + rng.integers(-200_000, 200_000, 2000)
    keep = np.ones(t.size, bool)
    keep[[500, 900, 901, 1500, 1501, 1502]] = False
    c = GapCounter()
    for part in np.array_split(t[keep], 13):
        c.add(part)
    g = c.gaps
    assert g.interval == pytest.approx(1e-3, rel=0.02)
    assert (g.count, g.missing, g.expected) == (2, 5, 1999)
    assert not g.warn  # 0.25 %


def test_a_clock_offset_set_live_is_no_gap() -> None:
    # the node's time_offset parameter set to -4 ms while data are buffered: the sums start
    # again, the wrench stamps buffered and to come move 4 ms back, and no gap is made
    rec = payload_recording(duration=8.0, noise=NOISY, seed=9)
    ident = Identifier(PipelineSettings(window=1.0))
    step = NS // 4
    t0 = int(rec.pose_stamps[0])
    for lo in range(t0, int(rec.pose_stamps[-1]) + step, step):
        if lo == t0 + 21 * step:  # 5.25 s, a quarter of a window buffered
            assert ident.configure(replace(ident.settings, time_offset=-0.004))
        p = (rec.pose_stamps >= lo) & (rec.pose_stamps < lo + step)
        w = (rec.wrench_stamps >= lo) & (rec.wrench_stamps < lo + step)
        ident.push(
            PoseBatch(rec.pose_stamps[p], rec.positions[p], rec.quaternions[p]),
            WrenchBatch(rec.wrench_stamps[w], rec.forces[w], rec.torques[w]),
        )
    ident.flush()
    for g in ident.gaps.values():
        assert (g.count, g.missing) == (0, 0), g
