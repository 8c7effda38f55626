"""The fleet: merging estimators (core), the per-bag work (offline), fayet_fleet on Dask.

Real parts throughout: bags written by the simulator into tmp folders, a real local Dask
cluster on 127.0.0.1, a separately started ``dask scheduler`` and ``dask worker`` processes
(free ports, killed in ``finally``), SIGINT and SIGKILL sent to real processes.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest
from support import BAGS, NOISY, REPO, payload_recording, preprocess, run_cli

from fayet_ros import bag, sim
from fayet_ros.cli.fleet import fleet_parser
from fayet_ros.cli.fleet_client import local_client
from fayet_ros.cli.fleet_input import jobs_of
from fayet_ros.cli.fleet_merge import PAYLOAD_FIELDS, identify_fleet
from fayet_ros.cli.fleet_output import flat_columns
from fayet_ros.cli.fleet_task import BAG_FIELDS
from fayet_ros.cli.identify import identify_parser
from fayet_ros.cli.options import pipeline_settings, robot_input
from fayet_ros.core.estimator import Estimator, EstimatorSettings
from fayet_ros.core.sums import FayetSums
from fayet_ros.core.uncertainty import uncertainty
from fayet_ros.pipeline.identification import RecordingError
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.offline import OFFLINE, bag_sums, identify_bag
from fayet_ros.pipeline.recordings import write_recording

_spec = importlib.util.spec_from_file_location('bench_fleet', REPO / 'bench' / 'bench_fleet.py')
assert _spec is not None and _spec.loader is not None
bench_fleet = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_fleet)

BIN = Path(sys.executable).parent
RTOL = 1e-12  # merges of the same sums in another order or process: rounding only


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / np.abs(b).max())


def _sums_close(a: FayetSums, b: FayetSums) -> None:
    for name in ('P', 'Q', 'X', 'C', 'G'):
        assert _rel(getattr(a, name), getattr(b, name)) <= RTOL, name
    for name in ('c_torque', 'c_force', 'duration'):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=RTOL), name
    assert a.count == b.count


# ---------------------------------------------------------------------- core: the merge
def _block_ends(weights: np.ndarray, block: float) -> list[int]:
    """Sample indices after which Estimator.update closes a block (its cutting rule)."""
    ends, start = [], 0
    while start < weights.size:
        cum = np.cumsum(weights[start:])
        n = int(np.searchsorted(cum, block - 1e-12, 'left')) + 1
        if start + n > weights.size:
            break
        start += n
        ends.append(start)
    return ends


# one block length (1 s): the blocks of the parts and of the whole are cut alike
ONE_LENGTH = EstimatorSettings(block=1.0, min_block=1.0)


@pytest.fixture(scope='module')
def two_recordings():
    a = preprocess(payload_recording(seed=11, duration=20.0, noise=NOISY))
    b = preprocess(payload_recording(seed=12, duration=20.0, noise=NOISY))
    # A ends where a block closes: then its blocks and B's are the same in both runs
    cut = _block_ends(a.weights, ONE_LENGTH.block)[-1]
    return (a.Psi[:cut], a.Gamma[:cut], a.weights[:cut]), (b.Psi, b.Gamma, b.weights)


def test_merge_equals_the_concatenated_data_without_a_lag_across(two_recordings):
    A, B = two_recordings
    whole = Estimator(ONE_LENGTH)
    whole.update(*A)
    whole.break_chain()  # the second recording does not follow the first
    whole.update(*B)
    a, b = Estimator(ONE_LENGTH), Estimator(ONE_LENGTH)
    a.update(*A)
    b.update(*B)
    a.solve()  # an estimate before the merge does not matter: the merged one starts cold
    merged = Estimator(ONE_LENGTH)
    merged.merge(a)
    merged.merge(b)
    assert merged.Z is None
    _sums_close(merged.sums, whole.sums)
    whole.scores.flush()
    assert merged.scores.blocks == whole.scores.blocks == a.scores.blocks + b.scores.blocks
    assert _rel(merged.scores.Y0, whole.scores.Y0) <= RTOL
    assert _rel(merged.scores.Y1, whole.scores.Y1) <= RTOL
    merged.solve()
    whole.solve()
    assert _rel(merged.Z, whole.Z) <= 1e-10
    # the same covariance at the same estimate (it depends on the scores and sums alone)
    assert whole.Z is not None
    um = uncertainty(merged.sums, merged.scores, whole.Z, force_weight=whole.force_weight)
    uw = uncertainty(whole.sums, whole.scores, whole.Z, force_weight=whole.force_weight)
    assert um.known and _rel(um.cov, uw.cov) <= 1e-10
    # with a lag-1 link across the two recordings the middle matrix would differ
    linked = Estimator(ONE_LENGTH)
    linked.update(*A)
    linked.update(*B)
    linked.scores.flush()
    assert _rel(linked.scores.Y1, merged.scores.Y1) > 1e-6


def test_merge_of_block_ladders_keeps_the_lengths_both_keep(two_recordings):
    A, B = two_recordings
    # 19 s: enough 1 s blocks for ten unknowns (20 needed)? not quite; with B, yes
    long, short = Estimator(), Estimator()
    long.update(*[np.concatenate([x, y]) for x, y in zip(A, B, strict=True)])
    short.update(*(x[:1200] for x in B))  # 6 s: every length kept
    assert [lv.length for lv in long.ladder] == [1.0]  # pruned: the 1 s blocks are enough
    assert [lv.length for lv in short.ladder] == [1.0, 0.5, 0.25]
    merged = Estimator()
    merged.merge(short)
    assert [lv.length for lv in merged.ladder] == [1.0, 0.5, 0.25]
    merged.merge(long)
    assert [lv.length for lv in merged.ladder] == [1.0]
    assert merged.scores.blocks == long.scores.blocks + short.ladder[0].scores.blocks
    with pytest.raises(ValueError, match='blocks of'):
        Estimator(EstimatorSettings(block=2.0)).merge(short)


def test_folded_scores_give_the_same_middle_matrix(two_recordings):
    A, _ = two_recordings
    est = Estimator(EstimatorSettings(bias=True))
    est.update(*A)
    scores = est.scores
    folded = scores.folded()
    assert np.array_equal(folded.Y0, folded.Y0.T) and not folded.Y1.any()
    assert folded.blocks == scores.blocks
    rng = np.random.default_rng(2)
    for _ in range(3):
        x, s = rng.normal(size=16), float(rng.uniform(0.01, 1.0))
        assert _rel(folded.middle(x, s), scores.middle(x, s)) <= RTOL


def test_merge_order_changes_only_rounding(two_recordings):
    A, B = two_recordings
    parts = []
    for data in (A, B, (A[0][::2], A[1][::2], A[2][::2])):
        e = Estimator()
        e.update(*data)
        parts.append(e)
    forward, backward = Estimator(), Estimator()
    for e in parts:
        forward.merge(e)
    for e in reversed(parts):
        backward.merge(e)
    _sums_close(forward.sums, backward.sums)
    forward.solve()
    backward.solve()
    assert _rel(forward.Z, backward.Z) <= 1e-10


def test_merge_refuses_other_unknowns_and_state_arrays_are_checked(two_recordings):
    A, _ = two_recordings
    plain, biased = Estimator(), Estimator(EstimatorSettings(bias=True))
    biased.update(*A)
    with pytest.raises(ValueError, match='got 16'):
        plain.merge(biased)
    state = biased.to_arrays()
    with pytest.raises(ValueError, match='unknowns'):
        Estimator().load_arrays(state)
    del state['level0_score_Y0']
    with pytest.raises(ValueError, match='lacks'):
        Estimator(EstimatorSettings(bias=True)).load_arrays(state)


# ---------------------------------------------------------------------- offline: a bag's sums
def _write(path: Path, *, seed: int, duration: float, body=None) -> Path:
    rec = sim.payload_experiment(
        duration=duration,
        gravity=[0.0, 0.0, -9.81],
        noise=NOISY,
        rng=np.random.default_rng(seed),
        body=body,
    )
    write_recording(rec, str(path))
    return path


def test_bag_sums_is_the_identification_of_the_bag(tmp_path):
    path = str(_write(tmp_path / 'one', seed=3, duration=14.0))
    state = bag_sums(path)
    assert all(isinstance(v, np.ndarray) for v in state.values())
    res = identify_bag(path)
    est = Estimator(OFFLINE.estimator)
    est.load_arrays(state)
    assert res.estimate is not None and res.parameters is not None
    assert est.parameters is not None
    # the same numbers, not merely close: the same sums and estimate
    assert est.parameters.mass == res.parameters.mass
    np.testing.assert_array_equal(est.parameters.inertia, res.parameters.inertia)
    u, ur = est.uncertainty(), res.estimate.uncertainty
    assert u is not None and ur is not None and u.known
    # the lag-1 products folded into Y0: the same covariance to rounding, which the
    # covariance amplifies: at the estimate the block scores nearly cancel (M is a small
    # difference of the large products in Y0), 5e-10 relative here
    assert _rel(u.cov, ur.cov) <= 1e-8
    assert int(state['count']) == res.samples and float(state['duration']) == res.duration
    assert tuple(state['messages']) == res.messages
    # never the samples: the size does not grow with the recording (a long one keeps fewer
    # block lengths: its longest has enough blocks)
    longer = bag_sums(str(_write(tmp_path / 'long', seed=4, duration=60.0)))
    assert sum(v.nbytes for v in longer.values()) <= sum(v.nbytes for v in state.values())


def test_merged_bags_equal_one_pipeline_over_both_recordings(tmp_path):
    paths = [str(_write(tmp_path / f'b{i}', seed=20 + i, duration=12.0)) for i in range(2)]
    merged = Estimator(OFFLINE.estimator)
    for p in paths:
        e = Estimator(OFFLINE.estimator)
        e.load_arrays(bag_sums(p))
        merged.merge(e)
    merged.solve()
    # one identifier over both recordings, one stream each (as the node would see them)
    ident = Identifier(OFFLINE)
    for p in paths:
        for chunk in bag.iter_chunks(p, pose_topic='/pose', wrench_topic='/wrench'):
            ident.push(chunk.pose, chunk.wrench)
        ident.flush()
    final = ident.flush(cold=True)
    assert final is not None
    _sums_close(merged.sums, ident.estimator.sums)
    assert _rel(merged.H, final.H) <= 1e-10


def test_a_bag_without_usable_samples_is_a_recording_error(tmp_path):
    rec = sim.payload_experiment(duration=3.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(1))
    late = sim.Recording(
        rec.pose_stamps,
        rec.positions,
        rec.quaternions,
        rec.wrench_stamps + 3_600_000_000_000,  # the wrench an hour later: nothing aligns
        rec.forces,
        rec.torques,
        rec.wrench_frame,
        rec.truth,
    )
    write_recording(late, str(tmp_path / 'late'))
    with pytest.raises(RecordingError, match='no usable samples'):
        bag_sums(str(tmp_path / 'late'))


# ---------------------------------------------------------------------- the fleet on Dask
PAYLOADS, RECORDINGS, SECONDS = 3, 4, 6.0


@pytest.fixture(scope='module')
def fleet(tmp_path_factory):
    """3 payloads x 4 noisy recordings of 6 s (the bench's fleet, smaller), and a damaged
    recording of p00 (storage file overwritten with random bytes) and of p01 (cut after 64
    bytes); the manifest lists them last."""
    folder = tmp_path_factory.mktemp('fleet')
    manifest, truth = bench_fleet.make_fleet(
        folder, payloads=PAYLOADS, recordings=RECORDINGS, duration=SECONDS, damaged=False
    )
    rng = np.random.default_rng(7)
    rows = manifest.read_text().splitlines()
    for name, how in (('p00', 'random'), ('p01', 'truncated')):
        path = folder / name / f'damaged_{how}'
        _write(path, seed=99, duration=SECONDS)
        bench_fleet._damage(path, how, rng)
        rows.append(f'{name}/damaged_{how},{name}')
    manifest.write_text('\n'.join(rows) + '\n')
    return manifest, truth


@pytest.fixture(scope='module')
def client():
    with local_client(2) as c:
        yield c


def _jobs(manifest: Path, *extra: str):
    return jobs_of(fleet_parser().parse_args(['--manifest', str(manifest), *extra]))


def _serial(jobs) -> dict[str, Estimator]:
    """The same bags' sums computed and merged in this process, in bag order."""
    acc: dict[str, Estimator] = {}
    for job in jobs:
        try:
            state = bag_sums(job.path, job.settings)
        except Exception:  # noqa: BLE001 - the damaged ones
            continue
        e = Estimator(job.settings.estimator)
        e.load_arrays(state)
        acc.setdefault(job.payload, Estimator(job.settings.estimator)).merge(e)
    for e in acc.values():
        e.solve()
    return acc


def test_fleet_rows_errors_and_the_exact_merge(fleet, client):
    manifest, truth = fleet
    jobs = _jobs(manifest)
    finished: list[int] = []
    res = identify_fleet(jobs, client, progress=lambda r: finished.append(r.index))
    assert sorted(finished) == list(range(len(jobs)))
    assert [row['bag'] for row in res.bags] == [j.path for j in jobs]
    assert all(list(row) == list(BAG_FIELDS) for row in res.bags)
    bad = {Path(r['bag']).name: r for r in res.bags if r['status'] == 'error'}
    assert sorted(bad) == ['damaged_random', 'damaged_truncated']
    for row in bad.values():
        assert row['error'] and '\n' not in row['error'] and row['mass'] is None
        assert 'cannot read' in row['error'] or 'no usable samples' in row['error'], row['error']
    assert res.ok == PAYLOADS * RECORDINGS and res.misfits == 0
    for row in res.bags:
        if row['status'] == 'ok':
            assert row['fit_ok'] is True and set(row['identified']) == {'mass', 'com', 'inertia'}
        else:
            assert row['fit_ok'] is None and row['identified'] is None, row
    serial = _serial(jobs)
    assert [p['payload'] for p in res.payloads] == list(truth)
    for row in res.payloads:
        assert list(row) == list(PAYLOAD_FIELDS) and row['status'] == 'ok'
        assert row['bags'] == RECORDINGS
        assert row['merged'] == [
            r['bag'] for r in res.bags if r['payload'] == row['payload'] and r['status'] == 'ok'
        ]
        assert row['left_out'] == [] and all(row['identified'].values())
        assert row['failed'] == (1 if row['payload'] in ('p00', 'p01') else 0)
        ref = serial[row['payload']]
        assert _rel(row['pseudo_inertia'], ref.H) <= RTOL
        assert row['samples'] == ref.sums.count
        # four recordings: half the standard deviation of one (sqrt(4)), give or take
        singles = [
            r['std']['mass'] for r in res.bags if r['payload'] == row['payload'] and r['std']
        ]
        assert len(singles) == RECORDINGS
        assert row['std']['mass'] < 0.75 * float(np.median(singles)), (row['std'], singles)
    singles = [r for r in res.bags if r['status'] == 'ok']
    # a bag's row is its own identification
    one = identify_bag(jobs[0].path, jobs[0].settings)
    assert one.parameters is not None and singles[0]['mass'] == one.parameters.mass
    assert one.estimate is not None and one.estimate.fit is not None
    assert singles[0]['fit_ok'] is one.estimate.fit.ok
    assert singles[0]['identified'] == one.estimate.identified


def test_fleet_result_does_not_depend_on_the_completion_order(fleet, client, tmp_path):
    manifest, _ = fleet
    # a payload whose first bag is long: with two workers its later bags finish first
    _write(tmp_path / 'long', seed=5, duration=60.0)
    short = [f'{manifest.parent}/p02/r{r:02d}' for r in range(RECORDINGS)]
    listing = tmp_path / 'order.csv'
    listing.write_text(
        'bag,payload\n' + ''.join(f'{b},slow\n' for b in [tmp_path / 'long', *short])
    )
    jobs = _jobs(listing)
    runs = []
    for window in (1, None):  # one at a time (in order), then many at once
        order: list[int] = []
        res = identify_fleet(
            jobs, client, window=window, progress=lambda r, o=order: o.append(r.index)
        )
        runs.append((res, order))
    assert runs[0][1] == sorted(runs[0][1])
    assert runs[1][1] != sorted(runs[1][1]), 'the tasks finished in order: nothing shown'
    assert runs[1][0].payloads == runs[0][0].payloads  # bit for bit
    assert runs[1][0].bags == runs[0][0].bags


def test_fleet_command_outputs(fleet, tmp_path):
    manifest, _ = fleet
    out = tmp_path / 'fleet.json'
    proc = run_cli('fayet_fleet', '--manifest', str(manifest), '--jobs', '2', '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert set(doc) == {'bags', 'payloads'}
    assert len(doc['bags']) == PAYLOADS * RECORDINGS + 2 and len(doc['payloads']) == PAYLOADS
    printed = run_cli('fayet_fleet', '--manifest', str(manifest), '--jobs', '1')
    assert printed.returncode == 0, printed.stderr
    assert 'p02' in printed.stdout and 'damaged_random' in printed.stdout
    # the same rows as CSV and Parquet tables (two files each)
    for suffix in ('csv', 'parquet'):
        proc = run_cli(
            'fayet_fleet', '--manifest', str(manifest), '--out', str(tmp_path / f'f.{suffix}')
        )
        assert proc.returncode == 0, proc.stderr
    for kind in ('bags', 'payloads'):
        names = [n for n, _ in flat_columns(kind)]
        with open(tmp_path / f'f-{kind}.csv', newline='') as f:
            rows = list(csv.DictReader(f))
        assert list(rows[0]) == names and len(rows) == len(doc[kind])
        import pyarrow.parquet as pq

        table = pq.read_table(tmp_path / f'f-{kind}.parquet')
        assert table.column_names == names and table.num_rows == len(doc[kind])
        for i, row in enumerate(doc[kind]):
            if row['mass'] is not None:
                assert float(rows[i]['mass']) == row['mass']
                assert table.column('mass')[i].as_py() == row['mass']
                assert table.column('izz')[i].as_py() == row['inertia'][2][2]
            else:
                assert rows[i]['mass'] == '' and table.column('mass')[i].as_py() is None
            flags = {f'identified_{k}': v for k, v in (row['identified'] or {}).items()}
            for name, value in flags.items():
                assert table.column(name)[i].as_py() is value
                assert rows[i][name] == str(value)
        if kind == 'bags':
            assert table.column('fit_ok').to_pylist() == [r['fit_ok'] for r in doc['bags']]
    assert table.column('h44').to_pylist() == [p['pseudo_inertia'][3][3] for p in doc['payloads']]
    for name in ('merged', 'left_out'):  # lists of bags: as such in Parquet, JSON in CSV
        assert table.column(name).to_pylist() == [p[name] for p in doc['payloads']]
        assert [json.loads(r[name]) for r in rows] == [p[name] for p in doc['payloads']]


def test_fleet_bags_and_folders_each_their_own_payload(fleet, tmp_path):
    manifest, _ = fleet
    folder = manifest.parent / 'p02'
    proc = run_cli('fayet_fleet', str(folder), '--out', str(tmp_path / 'o.json'))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / 'o.json').read_text())
    names = sorted(str(p) for p in folder.iterdir())
    assert [r['bag'] for r in doc['bags']] == names
    assert [p['payload'] for p in doc['payloads']] == names


def test_a_cut_bag_is_salvaged_and_says_so(tmp_path):
    path = _write(tmp_path / 'cut', seed=8, duration=SECONDS)
    storage = next(path.glob('*.mcap'))
    data = storage.read_bytes()
    storage.write_bytes(data[: int(0.6 * len(data))])  # a recording cut short
    out = tmp_path / 'cut.json'
    proc = run_cli('fayet_fleet', str(path), '--jobs', '1', '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(out.read_text())['bags']
    assert row['status'] == 'ok' and 0 < row['samples'] < 0.8 * SECONDS * 200
    lines = [line for line in proc.stderr.splitlines() if line.startswith('warning: ')]
    assert len(lines) == 1 and f'{path}: bag damaged' in lines[0], proc.stderr
    # the row says what was salvaged, as fayet_identify's JSON does
    salvaged = row['salvaged']
    assert set(salvaged) == {'reason', 'messages', 'bytes_skipped', 'chunks_lost'}
    assert salvaged['messages'] > 0 and salvaged['reason']
    identified = json.loads(run_cli('fayet_identify', str(path), '--json').stdout)
    assert identified['salvaged'] == salvaged
    csv_out = tmp_path / 'cut.csv'
    assert run_cli('fayet_fleet', str(path), '--jobs', '1', '--out', str(csv_out)).returncode == 0
    with open(tmp_path / 'cut-bags.csv') as f:
        (flat,) = csv.DictReader(f)
    assert flat['salvaged_reason'] == salvaged['reason']
    assert int(flat['salvaged_messages']) == salvaged['messages']


def test_poses_from_a_robot_stack(tmp_path):
    arm = str(BAGS / 'arm_noisy')
    out = tmp_path / 'arm.json'
    proc = run_cli('fayet_fleet', arm, '--joint-states', '/joint_states', '--jobs', '1',
                   '--out', str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(out.read_text())['bags']
    args = identify_parser().parse_args([arm, '--joint-states', '/joint_states'])
    one = identify_bag(arm, pipeline_settings(args), robot=robot_input(args))
    assert row['status'] == 'ok' and one.parameters is not None
    assert row['mass'] == one.parameters.mass
    # without a pose source option the bag has no PoseStamped topic: its row says so
    proc = run_cli('fayet_fleet', arm, '--jobs', '1', '--out', str(out))
    assert proc.returncode == 1
    (row,) = json.loads(out.read_text())['bags']
    assert row['status'] == 'error' and '--joint-states' in row['error'], row['error']


def test_manifest_wrench_frame_per_bag(tmp_path, client):
    body = sim.payload_body()
    for frame in ('body', 'world'):
        rec = sim.payload_experiment(
            duration=SECONDS,
            gravity=[0.0, 0.0, -9.81],
            wrench_frame=frame,
            noise=NOISY,
            rng=np.random.default_rng(31),
            body=body,
        )
        write_recording(rec, str(tmp_path / frame))
    listing = tmp_path / 'frames.csv'
    listing.write_text('bag,payload,wrench_frame\nbody,tool,\nworld,tool,world\n')
    out = tmp_path / 'frames.json'
    # with the sensor's offset not estimated the two recordings have the same unknowns
    proc = run_cli('fayet_fleet', '--manifest', str(listing), '--bias', 'zero', '--jobs', '1',
                   '--out', str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    for row in [*doc['bags'], *doc['payloads']]:
        assert abs(row['mass'] - body.mass) < 1e-3 * body.mass, row
    # by default the body-frame bag estimates the offset and the world-frame one does not:
    # each is identified, and the payload says why they do not merge
    proc = run_cli('fayet_fleet', '--manifest', str(listing), '--jobs', '1', '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert [r['status'] for r in doc['bags']] == ['ok', 'ok']
    assert all(abs(r['mass'] - body.mass) < 1e-3 * body.mass for r in doc['bags'])
    (row,) = doc['payloads']
    assert row['status'] == 'error' and row['mass'] is None
    assert 'cannot merge' in row['error'] and 'unknowns' in row['error'], row['error']
    # the world-frame bag read as body-frame (the command line's default) does not fit: a
    # misfit, left out of its payload, whose merge is then the good bag's alone
    listing.write_text('bag,payload\nbody,tool\nworld,tool\n')
    jobs = _jobs(listing)
    res = identify_fleet(jobs, client)
    assert [r['status'] for r in res.bags] == ['ok', 'misfit']
    good, wrong = res.bags
    assert good['fit_ok'] is True and all(good['identified'].values())
    assert wrong['fit_ok'] is False and not any(wrong['identified'].values())
    assert wrong['error'].startswith('the fit is ') and 'x the noise' in wrong['error']
    assert abs(wrong['mass'] - body.mass) > 0.01 * body.mass, wrong  # what it would add
    (row,) = res.payloads
    assert row['status'] == 'ok' and row['bags'] == 1 and row['failed'] == 0
    assert row['merged'] == [good['bag']] and row['left_out'] == [wrong['bag']]
    alone = _serial(jobs[:1])['tool']
    assert _rel(row['pseudo_inertia'], alone.H) <= RTOL
    assert row['samples'] == alone.sums.count and row['mass'] == good['mass']
    assert f'{wrong["bag"]}: misfit (left out of tool): the fit is' in '\n'.join(res.warnings)
    # merged anyway on request: both, as a plain merge would, and the wrong bag pulls it off
    res = identify_fleet(jobs, client, merge_misfits=True)
    assert [r['status'] for r in res.bags] == ['ok', 'misfit']
    (row,) = res.payloads
    assert row['merged'] == [good['bag'], wrong['bag']] and row['left_out'] == []
    both = _serial(jobs)['tool']
    assert _rel(row['pseudo_inertia'], both.H) <= RTOL
    assert abs(row['mass'] - body.mass) > 0.1 * body.mass, row['mass']
    # misfits alone: nothing to merge, an error; --merge-misfits merges them
    listing.write_text('bag,payload\nworld,tool\n')
    proc = run_cli('fayet_fleet', '--manifest', str(listing), '--jobs', '1', '--out', str(out))
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith('error: no bag fits the rigid-body model')
    doc = json.loads(out.read_text())
    assert doc['bags'][0]['status'] == 'misfit' and doc['payloads'][0]['status'] == 'error'
    assert doc['payloads'][0]['left_out'] == [doc['bags'][0]['bag']]
    assert '--merge-misfits' in doc['payloads'][0]['error']
    proc = run_cli('fayet_fleet', '--manifest', str(listing), '--jobs', '1', '--out', str(out),
                   '--merge-misfits')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(out.read_text())['payloads']
    assert row['status'] == 'ok' and row['merged'] == [doc['bags'][0]['bag']], row


@pytest.mark.parametrize(
    ('args', 'code', 'words'),
    [
        ([], 2, 'expected bags'),
        ([str(BAGS / 'payload_noisy'), '--joint-states', '/j', '--tf'], 2, 'exclude each other'),
        ([str(BAGS / 'payload_noisy'), '--reaction', '--wrench-sign', 'body'], 2, 'contradict'),
        ([str(BAGS / 'payload_noisy'), '--cutoff', 'inf'], 2, 'finite frequency'),
        (['x', '--scheduler', 'udp://h:1'], 2, 'tcp://HOST:PORT'),
        (['x', '--jobs', '0'], 2, '>= 1'),
        (['x', '--out', 'table.txt'], 2, '.json'),
        (['/no/such/bag'], 1, 'no such bag or folder'),
        (['--manifest', '/no/such.csv'], 1, 'cannot read manifest'),
    ],
)
def test_fleet_bad_input_is_one_line(args, code, words):
    proc = run_cli('fayet_fleet', *args)
    assert proc.returncode == code
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and words in lines[0], lines


def test_fleet_bad_manifests(fleet, tmp_path):
    manifest, _ = fleet
    first_bag = manifest.read_text().splitlines()[1].split(',')[0]
    cases = {
        'bag,tool\nx,y\n': 'expected the columns bag,payload',
        f'bag,payload,wrench_frame\n{first_bag},p,sideways\n': 'line 2: wrench_frame',
        f'bag,payload\n{first_bag},\n': 'line 2: empty payload',
        f'bag,payload\n{first_bag},a\n{first_bag},b\n': 'listed twice',
    }
    for text, words in cases.items():
        path = manifest.parent / 'bad.csv'
        path.write_text(text)
        proc = run_cli('fayet_fleet', '--manifest', str(path))
        assert proc.returncode == 1, text
        assert proc.stderr.startswith('error: ') and words in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    # only damaged bags: their rows are written, and the exit status says it
    path = manifest.parent / 'bad.csv'
    path.write_text('bag,payload\np00/damaged_random,p00\n')
    proc = run_cli('fayet_fleet', '--manifest', str(path), '--out', str(tmp_path / 'b.json'))
    assert proc.returncode == 1 and 'no bag could be identified' in proc.stderr
    rows = json.loads((tmp_path / 'b.json').read_text())
    assert rows['bags'][0]['status'] == 'error' and rows['payloads'][0]['status'] == 'error'


def _live(pgid: int) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(['status']):
        try:
            if os.getpgid(p.pid) == pgid and p.info['status'] != psutil.STATUS_ZOMBIE:
                out.append(p)
        except (ProcessLookupError, psutil.Error):
            pass
    return out


MANY = 24


@pytest.fixture(scope='module')
def many(fleet, tmp_path_factory):
    """A folder of MANY bags (hard links to the files of p02's four), each its own payload:
    a run long enough (about 0.1 s a bag) to be interrupted or to lose a worker half way."""
    manifest, _ = fleet
    folder = tmp_path_factory.mktemp('many')
    for i in range(MANY):
        source = manifest.parent / 'p02' / f'r{i % RECORDINGS:02d}'
        target = folder / f'copy{i:02d}'
        target.mkdir()
        for f in source.iterdir():
            os.link(f, target / f.name)
    return folder


def test_ctrl_c_stops_cleanly_and_writes_nothing(many, tmp_path):
    out = tmp_path / 'never.json'
    proc = subprocess.Popen(
        [str(BIN / 'fayet_fleet'), str(many), '--jobs', '1', '--out', str(out),
         '--progress', 'always'],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group: SIGINT to it as a terminal would
    )  # fmt: skip
    try:
        # wait for the first bags done (tqdm's bar on stderr), then Ctrl-C the whole group
        seen = b''
        assert proc.stderr is not None
        os.set_blocking(proc.stderr.fileno(), False)
        deadline = time.monotonic() + 60
        while not any(f' {k}/{MANY} '.encode() in seen for k in (2, 3, 4, 5)):
            assert time.monotonic() < deadline and proc.poll() is None, seen
            seen += proc.stderr.read() or b''
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
        os.set_blocking(proc.stderr.fileno(), True)
        err = (seen + proc.stderr.read()).decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err.rstrip().splitlines()[-1] == 'error: interrupted (nothing written)'
    assert 'Traceback' not in err, err
    assert not out.exists() and not list(tmp_path.iterdir())
    deadline = time.monotonic() + 20
    while _live(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _live(proc.pid)


@pytest.fixture
def external_cluster(tmp_path):
    cluster = bench_fleet.ExternalCluster(2, tmp_path)
    try:
        from distributed import Client

        with Client(cluster.address, set_as_default=False, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
            # every socket of the scheduler, the nannies and the workers on 127.0.0.1
            procs = [psutil.Process(p.pid) for p in cluster.procs]
            children = [c for p in procs for c in p.children(recursive=True)]
            for proc in [*procs, *children]:
                for conn in proc.net_connections('inet'):
                    if conn.status == psutil.CONN_LISTEN:
                        assert conn.laddr.ip == '127.0.0.1', (proc.cmdline(), conn)
        yield cluster
    finally:
        cluster.close()


def test_separate_scheduler_and_workers_and_a_killed_worker(many, tmp_path, external_cluster):
    local = tmp_path / 'local.json'
    proc = run_cli('fayet_fleet', str(many), '--jobs', '2', '--out', str(local))
    assert proc.returncode == 0, proc.stderr
    reference = json.loads(local.read_text())
    address = external_cluster.address
    remote = tmp_path / 'remote.json'
    proc = run_cli('fayet_fleet', str(many), '--scheduler', address, '--out', str(remote))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(remote.read_text()) == reference
    # again, killing a worker (SIGKILL) while it runs a bag: its tasks run again elsewhere
    killed = tmp_path / 'killed.json'
    run = subprocess.Popen(
        [str(BIN / 'fayet_fleet'), str(many), '--scheduler', address, '--out', str(killed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        pid, held = bench_fleet.kill_one_worker_mid_run(address, run)
        _, err = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert held >= 1
    with pytest.raises(psutil.NoSuchProcess):
        if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
            raise psutil.NoSuchProcess(pid)
    assert run.returncode == 0, err
    assert json.loads(killed.read_text()) == reference


# ---------------------------------------------------------------------- the 200 recordings
@pytest.mark.slow
def test_two_hundred_recordings(tmp_path):
    manifest, truth = bench_fleet.make_fleet(tmp_path / 'fleet')
    out = tmp_path / 'fleet.json'
    proc = run_cli('fayet_fleet', '--manifest', str(manifest), '--out', str(out), timeout=900)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert sum(r['status'] == 'ok' for r in doc['bags']) == 200
    errors = [r for r in doc['bags'] if r['status'] == 'error']
    assert len(errors) == 2 and all(r['error'] for r in errors)
    # the errors of the ten parameters, each normalised by its spread over the 200 single
    # recordings: RMS single / RMS merged is sqrt(10) = 3.16 in expectation; over 20
    # payloads (200 numbers) it is below 2.74 with probability < 1e-3 (chi-square)
    acc = bench_fleet.accuracy(doc, truth)
    assert acc['rms_ratio'] >= 2.5, acc['rms_ratio']
    # (that the merge is exact, the same as one process merging the same bags in bag order,
    # is test_fleet_rows_errors_and_the_exact_merge's, on the small fleet)
