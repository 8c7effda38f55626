"""Real, messy data: the damaged payload bag, jumps in time, damaged storage files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from support import BAGS, NOISY, errors, message_spans, run_cli

from fayet_ros import bag, sim
from fayet_ros.core.estimator import Estimator
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.sums import FayetSums
from fayet_ros.pipeline.recordings import write_recording
from fayet_ros.preprocess.preprocessor import Preprocessor
from fayet_ros.report import as_json


def test_damaged_bag_identifies_and_counts_by_cause():
    proc = run_cli('fayet_identify', str(BAGS / 'payload_damaged'), '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    e = out['error']
    assert e['mass_rel'] <= 2e-3 and e['com_m'] <= 1e-3 and e['inertia_rel'] <= 2e-2
    assert out['physically_consistent']
    # what sim.damage injected (scripts/make_bags.py, seed 5)
    rej = out['rejected_by_cause']
    for cause, n in [
        ('pose_nonfinite', 20),
        ('pose_zero_quaternion', 10),
        ('pose_zero_stamp', 10),
        ('wrench_zero_stamp', 30),
        ('pose_duplicate', 30),
        ('wrench_duplicate', 100),
        ('wrench_nonfinite', 50),
    ]:
        assert rej.get(cause) == n, cause
    # 40 spikes injected, one of them on a sample that is also NaN (a nonfinite rejection):
    # 39 reach the gate (test_spike_gate.py reproduces the damage)
    assert rej['wrench_spike'] == 39
    assert 55 <= rej['pose_no_wrench'] <= 65  # poses inside the 0.3 s wrench dropout
    assert 'pose_out_of_order' not in rej and 'wrench_out_of_order' not in rej  # reordered
    assert out['events']['time_jump_back'] == 1
    assert out['events']['pose_quaternion_normalised'] >= 95
    assert out['events']['pose_interpolated'] == 40
    assert out['rejected'] == sum(rej.values())
    # the good data around the bad samples is kept: the poses outside the dropouts are used
    assert out['samples'] > 0.9 * 6000


def test_jump_of_one_stream_only_and_a_lone_old_stamp():
    rec = sim.payload_experiment(
        duration=12.0, gravity=[0, 0, -9.81], noise=NOISY, rng=np.random.default_rng(3)
    )
    pre = Preprocessor()
    sums = FayetSums()
    half_p, half_w = rec.pose_stamps.size // 2, rec.wrench_stamps.size // 2
    shift = 3_600_000_000_000  # the pose clock restarts 1 h earlier half way through
    ps = rec.pose_stamps.copy()
    ps[half_p:] -= shift
    ps[1000] = ps[100]  # and a lone message with a stamp 4.5 s old
    for k in range(12):
        i = slice(k * ps.size // 12, (k + 1) * ps.size // 12)
        j = slice(k * rec.wrench_stamps.size // 12, (k + 1) * rec.wrench_stamps.size // 12)
        pre.push_poses(ps[i], rec.positions[i], rec.quaternions[i])
        pre.push_wrenches(rec.wrench_stamps[j], rec.forces[j], rec.torques[j])
        out = pre.step()
        sums.add(out.Psi, out.Gamma, out.weights)
    out = pre.finish()
    sums.add(out.Psi, out.Gamma, out.weights)
    assert pre.events['time_jump_back'] == 1
    assert pre.rejected['pose_stamp_outlier'] == 1  # the lone old stamp: neither jump nor stop
    # after the jump the pose stamps no longer match the wrench's: those poses find no wrench
    assert pre.rejected['pose_no_wrench'] > 0.8 * (ps.size - half_p)
    est = Estimator()
    est.sums = sums
    est.solve()
    err = errors(est.parameters, rec.truth)
    assert err['mass'] < 1e-3  # the first half alone
    _ = half_w


def test_a_reading_a_flipped_bit_made_huge_is_a_spike_and_no_numpy_warning():
    # a flipped exponent bit in a salvaged message: 1e300 N; numpy's warning would reach the
    # user's terminal as a line of its own
    import warnings

    rec = sim.payload_experiment(
        duration=4.0, gravity=[0, 0, -9.81], noise=NOISY, rng=np.random.default_rng(3)
    )
    forces = rec.forces.copy()
    forces[1500, 2] = 1e300
    pre = Preprocessor()
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
        pre.push_wrenches(rec.wrench_stamps, forces, rec.torques)
        pre.step()
        pre.finish()
    assert pre.rejected['wrench_spike'] == 1


@pytest.fixture()
def truncated_bag(tmp_path):
    src = BAGS / 'payload_noisy'
    dst = tmp_path / 'truncated'
    shutil.copytree(src, dst)
    mcap = next(dst.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    return dst


def test_a_cut_recording_is_identified_and_bad_storage_is_one_error(truncated_bag, tmp_path):
    # the recorder died half way: what it wrote is identified, exit 0, and the damage said in
    # one warning line and in the JSON's salvaged
    proc = run_cli('fayet_identify', str(truncated_bag), '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    s = out['salvaged']
    assert set(s) == {'reason', 'messages', 'bytes_skipped', 'chunks_lost'}
    assert proc.stderr.splitlines() == [
        f'warning: bag damaged ({s["reason"]}): read {s["messages"]} messages, skipped '
        f'{s["bytes_skipped"]} bytes, {s["chunks_lost"]} chunks lost'
    ]
    assert 'cut short' in s['reason'] and s['chunks_lost'] == 1 and s['bytes_skipped'] > 0
    # every pose and wrench message written before the cut, none after
    mcap = next((BAGS / 'payload_noisy').glob('*.mcap'))
    cut = next(truncated_bag.glob('*.mcap')).stat().st_size
    assert s['messages'] == sum(end <= cut for _, end in message_spans(mcap))
    assert 0.45 * 6000 < out['samples'] < 0.55 * 6000
    e = out['error']  # the damaged payload bag's bars (test_damaged_bag_identifies_...)
    assert e['mass_rel'] <= 2e-3 and e['com_m'] <= 1e-3 and e['inertia_rel'] <= 2e-2, e
    # a corrupt metadata.yaml
    broken = tmp_path / 'broken'
    shutil.copytree(BAGS / 'paper_1N', broken)
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    proc = run_cli('fayet_identify', str(broken))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and lines[0].startswith('error: ')
    # a file that is not a bag at all, given as a bare .mcap
    fake = tmp_path / 'fake.mcap'
    fake.write_bytes(b'not an mcap file' * 100)
    proc = run_cli('fayet_identify', str(fake))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and lines[0].startswith('error: ')


def _arrays(path):
    chunks = list(bag.iter_chunks(path, pose_topic='/pose', wrench_topic='/wrench'))
    fields = {
        'pose': ('stamps', 'positions', 'quaternions'),
        'wrench': ('stamps', 'forces', 'torques'),
    }
    return {
        f'{part}.{name}': np.concatenate([getattr(getattr(c, part), name) for c in chunks])
        for part, names in fields.items()
        for name in names
    }


# Regenerated bags are compared by value, not byte for byte: the forward dynamics (DOP853)
# and numpy's sin/cos round differently on other CPUs. Measured between two machines: 1e-14
# relative at most. A tolerance of 1e-10 of each array's largest value leaves four orders of
# margin for that, and is still broken by any real change of the simulator (a body 1 um or
# 1 ug off, the ODE tolerance loosened to 1e-10, a changed noise draw or stamp grid).
REGENERATION_RTOL = 1e-10


@pytest.mark.parametrize('name', ['paper_1N', 'payload_noisy'])
def test_bundled_bags_are_what_make_bags_regenerates(tmp_path, name):
    from importlib import util

    spec = util.spec_from_file_location('make_bags', BAGS.parent / 'scripts' / 'make_bags.py')
    make_bags = util.module_from_spec(spec)
    spec.loader.exec_module(make_bags)
    make, storage = make_bags.bags()[name]
    write_recording(make(), str(tmp_path / name), storage=storage)
    new, old = _arrays(tmp_path / name), _arrays(BAGS / name)
    assert new.keys() == old.keys()
    for key, value in old.items():
        if key.endswith('stamps'):
            np.testing.assert_array_equal(new[key], value, err_msg=key)
        else:
            atol = REGENERATION_RTOL * float(np.abs(value).max())
            np.testing.assert_allclose(new[key], value, rtol=0, atol=atol, err_msg=key)
    truth_new, truth_old = bag.read_inertia(tmp_path / name), bag.read_inertia(BAGS / name)
    for field in ('mass', 'com', 'inertia'):
        np.testing.assert_allclose(
            getattr(truth_new, field),
            getattr(truth_old, field),
            rtol=REGENERATION_RTOL,
            atol=0,
            err_msg=field,
        )


def test_lone_stamps_far_off_at_the_end_of_a_batch_do_not_disturb():
    # a stamp 1 h in the past, then one 1 h in the future, each the last of its batch
    rec = sim.payload_experiment(
        duration=10.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(2)
    )
    ps = rec.pose_stamps.copy()
    hour = 3_600_000_000_000
    ps[399] -= hour
    ps[799] += hour
    pre = Preprocessor()
    sums = FayetSums()
    for k in range(0, ps.size, 400):  # batches of 2 s
        i, j = slice(k, k + 400), slice(5 * k, 5 * (k + 400))
        pre.push_poses(ps[i], rec.positions[i], rec.quaternions[i])
        pre.push_wrenches(rec.wrench_stamps[j], rec.forces[j], rec.torques[j])
        out = pre.step()
        sums.add(out.Psi, out.Gamma, out.weights)
    out = pre.finish()
    sums.add(out.Psi, out.Gamma, out.weights)
    assert pre.rejected['pose_stamp_outlier'] == 2
    assert pre.events['time_jump_back'] == 0
    assert pre.rejected['pose_no_wrench'] == 0 and pre.rejected['wrench_out_of_order'] == 0
    assert sums.count > 0.9 * ps.size


# ---------------------------------------------------------------------------- fuzz of damage

# A recording damaged as disks, copies and recorders damage files, identified by fayet_identify
# as a user runs it: both storages (the bundled 30 s payload bags), seeded draws of each kind.
DAMAGE = (
    'cut',  # at 5 to 99 % of the file
    'flipped page',  # every bit of one 4 KiB page inverted
    'flipped bits',  # 1 to 16 single bits anywhere
    'zeroed 4 KiB',  # one page-aligned 4 KiB block zeroed
    'duplicated chunk',  # MCAP: a chunk written twice; SQLite: a page written over another
    'swapped chunks',  # two chunks (MCAP) or pages (SQLite) in each other's place
    'overwritten run',  # 1 B to 16 KiB of random bytes
)
FUZZ_BAGS = {
    'mcap': ('payload_noisy', ()),
    'sqlite3': ('payload_world_noisy', ('--wrench-frame', 'world')),
}
PAGE = 4096
# what a damaged recording that is identified must still give: the bars of the damaged payload
# bag (test_damaged_bag_identifies_and_counts_by_cause)
FUZZ_BARS = {'mass_rel': 2e-3, 'com_m': 1e-3, 'inertia_rel': 2e-2}


def _blocks(data: bytes, storage: str) -> list[tuple[int, int]]:
    """[start, end) of the file's MCAP chunk records, or of its SQLite pages after the first."""
    if storage == 'sqlite3':
        size = int.from_bytes(data[16:18], 'big')
        return [(k, k + size) for k in range(size, len(data) - size + 1, size)]
    out, pos = [], 8
    while pos + 9 <= len(data):
        end = pos + 9 + int.from_bytes(data[pos + 1 : pos + 9], 'little')
        if end > len(data):
            break
        if data[pos] == 0x06:
            out.append((pos, end))
        pos = end
    return out


def damage(data: bytes, storage: str, kind: str, rng: np.random.Generator) -> bytes:
    n = len(data)
    if kind == 'cut':
        return data[: int(n * rng.uniform(0.05, 0.99))]
    if kind == 'flipped page':
        at = int(rng.integers(0, n // PAGE)) * PAGE
        return data[:at] + bytes(b ^ 0xFF for b in data[at : at + PAGE]) + data[at + PAGE :]
    if kind == 'flipped bits':
        buf = bytearray(data)
        for at in rng.integers(0, n, int(rng.integers(1, 17))).tolist():
            buf[at] ^= 1 << int(rng.integers(8))
        return bytes(buf)
    if kind == 'zeroed 4 KiB':
        at = int(rng.integers(0, n // PAGE)) * PAGE
        return data[:at] + bytes(PAGE) + data[at + PAGE :]
    if kind == 'overwritten run':
        at, length = int(rng.integers(0, n)), int(rng.integers(1, 16385))
        return data[:at] + rng.integers(0, 256, length, np.uint8).tobytes() + data[at + length :]
    blocks = _blocks(data, storage)
    i, j = sorted(rng.choice(len(blocks), 2, replace=False).tolist())
    (a0, a1), (b0, b1) = blocks[i], blocks[j]
    if kind == 'duplicated chunk':
        if storage == 'mcap':  # chunk i written again after chunk j
            return data[:b1] + data[a0:a1] + data[b1:]
        return data[:b0] + data[a0:a1] + data[b1:]  # page i written over page j
    assert kind == 'swapped chunks', kind
    return data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]


def _hang(*_: object) -> None:
    raise TimeoutError('fayet_identify did not answer within 120 s')


def identify_damaged(case: int, storage: str, tmp_path) -> tuple[str, str]:
    """Case number -> (outcome, what it printed): 'identified' (exit 0, the fit holds, mass
    and COM identified, within FUZZ_BARS of the truth), 'refused' (exit != 0, one `error:`
    line after any `warning:` lines), 'misfit' (an estimate that says it does not fit or does
    not identify the mass or COM: exit 0 or 3, a warning line), or 'wrong' (anything else:
    an identified estimate off the truth, a traceback, other output)."""
    import contextlib
    import io
    import signal
    import warnings

    from fayet_ros.cli.identify import identify_main

    kind = DAMAGE[(case // 2) % len(DAMAGE)]
    rng = np.random.default_rng([17, case])
    name, options = FUZZ_BAGS[storage]
    path = tmp_path / f'{storage}-{case}'
    shutil.copytree(BAGS / name, path)
    storage_file = next(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
    storage_file.write_bytes(damage(storage_file.read_bytes(), storage, kind, rng))
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _hang)
    signal.alarm(120)
    try:
        # Python's warnings would reach the user's terminal as lines of their own
        with warnings.catch_warnings(record=True) as python_warnings:
            warnings.simplefilter('always')
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                status = identify_main([str(path), '--json', *options])
    except BaseException as exc:  # a traceback, a hang
        import traceback

        return 'wrong', f'{kind}: {"".join(traceback.format_exception(exc))}'
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        shutil.rmtree(path)
    lines = err.getvalue().splitlines() + [str(w.message) for w in python_warnings]
    said = f'{kind}: exit {status}; ' + ' | '.join(lines)
    if status not in (0, 3):
        clean = (
            len(lines) >= 1
            and lines[-1].startswith('error: ')
            and all(line.startswith('warning: ') for line in lines[:-1])
        )
        return ('refused' if clean else 'wrong'), said
    if not all(line.startswith('warning: ') for line in lines):
        return 'wrong', said
    res = json.loads(out.getvalue())
    identified = res['excitation']['identified']
    if not (res['fit']['ok'] and identified['mass'] and identified['com']):
        return 'misfit', said
    # against the intact bag's truth: the damage may have taken the bag's own truth message
    truth = bag.read_inertia(BAGS / name)
    est = InertialParameters(res['mass'], res['com'], res['inertia'])
    error = as_json.errors(est, InertialParameters(truth.mass, truth.com, truth.inertia))
    if status != 0 or any(error[k] > bar for k, bar in FUZZ_BARS.items()):
        return 'wrong', f'{said}; error {error}'
    return 'identified', said


@pytest.mark.parametrize(
    ('storage', 'cases'),
    [
        pytest.param('mcap', range(0, 40, 2), id='mcap'),
        pytest.param('sqlite3', range(1, 40, 2), id='sqlite3'),
        pytest.param('mcap', range(40, 100, 2), id='mcap-more', marks=pytest.mark.slow),
        pytest.param('sqlite3', range(41, 100, 2), id='sqlite3-more', marks=pytest.mark.slow),
    ],
)
def test_damaged_recordings_are_identified_or_refused_in_one_line(tmp_path, storage, cases):
    outcomes = {case: identify_damaged(case, storage, tmp_path) for case in cases}
    tally = {k: sum(o == k for o, _ in outcomes.values()) for k in ('identified', 'misfit')}
    tally['refused'] = sum(o == 'refused' for o, _ in outcomes.values())
    print(f'{storage}, {len(outcomes)} damaged copies: {tally}')
    for case, (outcome, said) in outcomes.items():
        if outcome != 'identified':
            print(f'  case {case} {outcome}: {said}')
    wrong = {case: said for case, (outcome, said) in outcomes.items() if outcome == 'wrong'}
    assert not wrong, wrong
    assert tally['identified'] >= 0.95 * len(outcomes), tally
