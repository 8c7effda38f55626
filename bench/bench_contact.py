"""The compensated wrench (``~/contact_wrench``) and the residual screening, measured on the
pipeline as the node drives it (windows of 1 s, input in 10 ms chunks as the node's
callbacks take it), over seeded noisy payload recordings with three pushes each:

- accuracy: contact wrench minus the injected one (sim.contact_wrench_at), RMS per axis
  over every wrench that got one, against the sensor's noise (0.2 N, 0.01 N m)
- delay: data time between a wrench's arrival and its contact wrench becoming known (what a
  subscriber waits at 1x, besides DDS)
- the screening: samples held out as contact, and the estimate's error

Prints figures; asserts nothing.
"""

from __future__ import annotations

from pathlib import Path
import statistics
import sys

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fayet_ros import sim  # noqa: E402
from fayet_ros.core.estimator import EstimatorSettings  # noqa: E402
from fayet_ros.pipeline.config import PipelineSettings  # noqa: E402
from fayet_ros.pipeline.identifier import Identifier  # noqa: E402
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch  # noqa: E402
from fayet_ros.report.as_json import errors  # noqa: E402

NS = 1_000_000_000
STEP = NS // 100  # 10 ms of data per push


def one(seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    rec = sim.payload_experiment(
        duration=30.0, gravity=[0.0, 0.0, -9.81], noise=sim.NOISY, rng=rng
    )
    contacts = sim.pushes(30.0, np.random.default_rng([seed, 1]))
    rec = sim.with_contacts(rec, contacts)
    ident = Identifier(
        PipelineSettings(window=1.0, estimator=EstimatorSettings(bias=True, lag=True))
    )
    ident.keep_recent = True
    t0 = int(rec.wrench_stamps[0])
    p0 = w0 = 0
    queue = np.zeros(0, np.int64)
    errs, delays = [], []
    for end in range(int(rec.pose_stamps[0]) + STEP, int(rec.pose_stamps[-1]), STEP):
        p1 = int(np.searchsorted(rec.pose_stamps, end))
        w1 = int(np.searchsorted(rec.wrench_stamps, end))
        ident.push(
            PoseBatch(rec.pose_stamps[p0:p1], rec.positions[p0:p1], rec.quaternions[p0:p1]),
            WrenchBatch(rec.wrench_stamps[w0:w1], rec.forces[w0:w1], rec.torques[w0:w1]),
        )
        queue = np.concatenate([queue, np.arange(w0, w1)])
        p0, w0 = p1, w1
        c = ident.contact_wrench(rec.wrench_stamps[queue])
        if c is None:
            queue = queue[rec.wrench_stamps[queue] > end - 5 * NS]
            continue
        ready = np.all(np.isfinite(c), axis=1)
        idx = queue[ready]
        F, M = sim.contact_wrench_at(contacts, (rec.wrench_stamps[idx] - t0) / NS)
        errs.append(c[ready] - np.concatenate([F, M], axis=1))
        delays += ((end - rec.wrench_stamps[idx]) / NS).tolist()
        queue = queue[~ready]
    ident.flush(cold=True)
    err = np.concatenate(errs)
    e = errors(ident.estimate.parameters, rec.truth) if ident.estimate else {}
    return {
        'force': float(np.sqrt(np.mean(err[:, :3] ** 2))),
        'torque': float(np.sqrt(np.mean(err[:, 3:] ** 2))),
        'covered': len(err) / rec.wrench_stamps.size,
        'delay_median': statistics.median(delays),
        'delay_max': max(delays),
        'contact_samples': ident.rejected.get('contact', 0),
        'mass': e.get('mass_rel', float('nan')),
        'com': e.get('com_m', float('nan')),
        'inertia': e.get('inertia_rel', float('nan')),
    }


def main() -> int:
    rows = [one(seed) for seed in range(5)]
    print(
        'seed | force RMS err | torque RMS err | wrenches | delay med/max | contact | '
        'mass, com, inertia'
    )
    for seed, r in enumerate(rows):
        print(
            f'{seed:4d} | {r["force"]:9.3f} N   | {r["torque"]:10.4f} N m | '
            f'{100 * r["covered"]:6.1f} % | {r["delay_median"]:.2f}/{r["delay_max"]:.2f} s | '
            f'{r["contact_samples"]:7d} | {100 * r["mass"]:.4f} %, {1e3 * r["com"]:.3f} mm, '
            f'{100 * r["inertia"]:.3f} %'
        )
    worst_f = max(r['force'] for r in rows)
    worst_m = max(r['torque'] for r in rows)
    print(
        f'worst: force {worst_f:.3f} N = {worst_f / sim.NOISY.force:.2f}x the sensor noise, '
        f'torque {worst_m:.4f} N m = {worst_m / sim.NOISY.torque:.2f}x (target <= 2x)'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
