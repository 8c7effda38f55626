"""Snapshot of what the Preprocessor makes of every bundled bag, to check a refactoring.

Usage:
    python scripts/preprocess_snapshot.py save DIR      # today's outputs into DIR/*.npz
    python scripts/preprocess_snapshot.py compare DIR   # this checkout's against DIR

Each case streams a recording through ``fayet_ros.preprocess.preprocessor.Preprocessor`` (bags
chunk by chunk as ``fayet_ros.bag.reader.iter_chunks`` yields them, ``step()`` after each,
``finish()`` at the end) and keeps the concatenated samples (Psi, Gamma, weights, stamps), the
length of every step's output, and the ``rejected`` / ``events`` counters. ``compare`` reports, per
case, whether the arrays are bitwise equal, else the largest difference relative to each
array's largest magnitude, and fails (exit 1) above 1e-12 or on any counter or length that
differs. The snapshot depends on the CPU's rounding, so it is kept out of the repository.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import json
from pathlib import Path
import sys

import numpy as np

from fayet_ros import bag, sim
from fayet_ros.preprocess import preprocessor
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings

BAGS = Path(__file__).resolve().parent.parent / 'bags'
NOISY = sim.Noise(position=1e-4, orientation=1e-3, force=0.2, torque=0.01)
GRAVITY = (0.0, 0.0, -9.81)
REL_TOL = 1e-12

# a stream: (pose stamps, positions, quaternions) and (wrench stamps, forces, torques) pieces
Piece = tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]


def bag_pieces(name: str, chunk_size: int = 20000) -> Callable[[], Iterator[Piece]]:
    def pieces() -> Iterator[Piece]:
        for c in bag.iter_chunks(
            BAGS / name, pose_topic='/pose', wrench_topic='/wrench', chunk_size=chunk_size
        ):
            p, w = c.pose, c.wrench
            yield (p.stamps, p.positions, p.quaternions), (w.stamps, w.forces, w.torques)

    return pieces


def split(poses: tuple, wrenches: tuple, chunks: int) -> Callable[[], Iterator[Piece]]:
    def pieces() -> Iterator[Piece]:
        n, m = poses[0].size, wrenches[0].size
        for k in range(chunks):
            i = slice(k * n // chunks, (k + 1) * n // chunks)
            j = slice(k * m // chunks, (k + 1) * m // chunks)
            yield tuple(a[i] for a in poses), tuple(a[j] for a in wrenches)

    return pieces


def jitter_dropout_slow_wrench() -> Callable[[], Iterator[Piece]]:
    rng = np.random.default_rng(9)
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(3))
    t = np.arange(4001) / 200.0 + rng.uniform(-5e-4, 5e-4, size=4001)
    t[0] = 0.0
    m = motion.sample(t)
    keep = (t < 7.0) | (t > 7.5)
    stamps = sim.STAMP_ORIGIN_NS + np.round(t * 1e9).astype(np.int64)
    poses = (stamps[keep], m.T[keep], preprocessor.matrix_to_quaternion(m.R)[keep])
    tw = np.arange(3001) / 150.0
    fw, tq = sim.inverse_dynamics(sim.payload_body(), motion.sample(tw), GRAVITY)
    wrenches = (sim.STAMP_ORIGIN_NS + np.round(tw * 1e9).astype(np.int64), fw, tq)
    return split(poses, wrenches, 5)


def holes_and_reorder() -> Callable[[], Iterator[Piece]]:
    rec = sim.payload_experiment(
        duration=12.0, gravity=GRAVITY, noise=NOISY, rng=np.random.default_rng(3)
    )
    rng = np.random.default_rng(4)
    n = rec.pose_stamps.size
    drop = np.zeros(n, bool)
    drop[rng.choice(np.arange(20, n - 20), 30, replace=False)] = True  # single missing poses
    drop[1000:1002] = True  # two in a row
    drop[1500:1504] = True  # four: a gap
    order = np.flatnonzero(~drop)
    for i in rng.choice(order.size - 3, size=100, replace=False):
        order[i], order[i + 3] = order[i + 3], order[i]
    poses = (rec.pose_stamps[order], rec.positions[order], rec.quaternions[order])
    wrenches = (rec.wrench_stamps, rec.forces, rec.torques)
    return split(poses, wrenches, 23)


def jump_one_stream() -> Callable[[], Iterator[Piece]]:
    rec = sim.payload_experiment(
        duration=12.0, gravity=GRAVITY, noise=NOISY, rng=np.random.default_rng(3)
    )
    ps = rec.pose_stamps.copy()
    ps[ps.size // 2 :] -= 3_600_000_000_000
    ps[1000] = ps[100]
    return split(
        (ps, rec.positions, rec.quaternions), (rec.wrench_stamps, rec.forces, rec.torques), 12
    )


def cases() -> dict[str, tuple[PreprocessSettings, Callable[[], Iterator[Piece]]]]:
    out: dict[str, tuple[PreprocessSettings, Callable[[], Iterator[Piece]]]] = {}
    world = PreprocessSettings(wrench_frame='world')
    for d in sorted(p.name for p in BAGS.iterdir() if p.is_dir()):
        s = world if 'world' in d else PreprocessSettings()
        if d.startswith(('seed_', 'paper_')):
            s = PreprocessSettings(cutoff=0.0)
        out[d] = (s, bag_pieces(d))
        out[f'{d}@997'] = (s, bag_pieces(d, 997))
    for name in ('payload_noisy', 'payload_damaged'):
        for label, s in [
            ('nofilter', PreprocessSettings(cutoff=0.0)),
            ('full', PreprocessSettings(edges='full')),
            ('nogate', PreprocessSettings(spike_gate=0.0)),
            ('gate4', PreprocessSettings(spike_gate=4.0)),
            ('stencil2', PreprocessSettings(stencil=2)),
            ('stencil5', PreprocessSettings(stencil=5)),
            ('latency0', PreprocessSettings(latency=0.0)),
            ('reaction', PreprocessSettings(wrench_sign=-1.0, cutoff=6.0)),
        ]:
            out[f'{name}:{label}'] = (s, bag_pieces(name, 3001))
    out['jitter_dropout_150Hz'] = (PreprocessSettings(), jitter_dropout_slow_wrench())
    out['holes_reorder'] = (PreprocessSettings(latency=0.1), holes_and_reorder())
    out['holes_reorder:full'] = (
        PreprocessSettings(latency=0.1, edges='full'),
        holes_and_reorder(),
    )
    out['jump_one_stream'] = (PreprocessSettings(), jump_one_stream())
    return out


def run(settings: PreprocessSettings, pieces: Callable[[], Iterator[Piece]]) -> dict:
    pre = Preprocessor(settings)
    outs, lengths = [], []
    for poses, wrenches in pieces():
        pre.push_poses(*poses)
        pre.push_wrenches(*wrenches)
        outs.append(pre.step())
        lengths.append(len(outs[-1]))
    outs.append(pre.finish())
    lengths.append(len(outs[-1]))
    return {
        'Psi': np.concatenate([o.Psi for o in outs]),
        'Gamma': np.concatenate([o.Gamma for o in outs]),
        'weights': np.concatenate([o.weights for o in outs]),
        'stamps': np.concatenate([o.stamps for o in outs]),
        'lengths': np.array(lengths),
        'counters': json.dumps(
            {
                'rejected': {k: v for k, v in sorted(pre.rejected.items()) if v},
                'events': {k: v for k, v in sorted(pre.events.items()) if v},
                'received': list(pre.received),
                'rate': pre.rate,
            }
        ),
    }


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[1] not in ('save', 'compare'):
        sys.stderr.write(__doc__.split('\n\n')[1] + '\n')
        return 2
    root = Path(argv[2])
    root.mkdir(parents=True, exist_ok=True)
    worst = 0.0
    failed = []
    for name, (settings, pieces) in cases().items():
        got = run(settings, pieces)
        path = root / (name.replace(':', '_').replace('@', '_at_') + '.npz')
        if argv[1] == 'save':
            np.savez(path, **got)
            print(f'{name}: {len(got["weights"])} samples, {got["counters"]}')
            continue
        ref = dict(np.load(path))
        notes = []
        if str(ref['counters']) != got['counters']:
            notes.append(f'counters {ref["counters"]} != {got["counters"]}')
        for key in ('stamps', 'lengths'):
            if ref[key].shape != got[key].shape or not np.array_equal(ref[key], got[key]):
                notes.append(f'{key} differ')
        bitwise, largest = True, 0.0
        for key in ('Psi', 'Gamma', 'weights'):
            a, b = ref[key], got[key]
            if a.shape != b.shape:
                notes.append(f'{key} shape {a.shape} != {b.shape}')
                continue
            if not np.array_equal(a, b):
                bitwise = False
                rel = float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))
                worst, largest = max(worst, rel), max(largest, rel)
                if rel > REL_TOL:
                    notes.append(f'{key} relative difference {rel:.3g}')
        close = f'close ({largest:.2g})'
        status = 'FAIL ' + '; '.join(notes) if notes else ('bitwise' if bitwise else close)
        if notes:
            failed.append(name)
        print(f'{name}: {status}')
    if argv[1] == 'compare':
        print(f'worst relative difference {worst:.3g}; {len(failed)} failed: {failed}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
