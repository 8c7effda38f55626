"""The compensated wrench (``~/contact_wrench``) and the residual screening, measured on the
pipeline as the node drives it (windows of 1 s, input in 10 ms chunks as the node's
callbacks take it), over seeded noisy payload recordings (200 Hz poses, 1 kHz wrenches,
sim.NOISY) with three 5-15 N pushes each:

- ``contact_filter: smoothed``, per seed: accuracy (contact wrench minus the injected one,
  sim.contact_wrench_at, RMS per axis over every wrench that got one, against the sensor's
  noise: 0.2 N, 0.01 N m); delay (data time between a wrench's arrival and its contact
  wrench becoming known); the screening (samples held out as contact) and the estimate's
  error
- ``contact_filter: causal``, per ``contact_delay``: the same accuracy of the contact wrench
  computed in each wrench's callback (the estimate of the windows so far, the poses so
  far), mean and worst over the seeds; and the lag floor: the error of the dynamic part
  from exact accelerations that are ``contact_delay`` late (Newton-Euler of the true body
  and motion, no noise), which no causal filter with that delay beats

    python bench/bench_contact.py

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
from fayet_ros.pipeline.contact import ContactCompensator  # noqa: E402
from fayet_ros.pipeline.identifier import Identifier  # noqa: E402
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch  # noqa: E402
from fayet_ros.report.as_json import errors  # noqa: E402
from fayet_ros.sim.dynamics import inverse_dynamics  # noqa: E402
from fayet_ros.sim.motions import SumOfSines  # noqa: E402

NS = 1_000_000_000
STEP = NS // 100  # 10 ms of data per push
GRAVITY = [0.0, 0.0, -9.81]
DELAYS = (0.0, 0.0025, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1)  # contact_delay [s]
SEEDS = range(5)


def rms(e: np.ndarray) -> tuple[float, float]:
    """RMS per axis of the force and of the torque columns of errors (n, 6)."""
    return float(np.sqrt(np.mean(e[:, :3] ** 2))), float(np.sqrt(np.mean(e[:, 3:] ** 2)))


def lag_floor(seed: int, rec: sim.Recording, delay: float) -> tuple[float, float]:
    """The error of exact accelerations ``delay`` s late (no noise): the recording's motion
    (payload_experiment draws it first from the seed) by Newton-Euler without gravity."""
    motion = SumOfSines.robot_excitation(np.random.default_rng(seed))
    t = (rec.wrench_stamps - rec.pose_stamps[0]) / NS
    t = t[t >= delay]
    now = inverse_dynamics(rec.truth, motion.sample(t), np.zeros(3))
    late = inverse_dynamics(rec.truth, motion.sample(t - delay), np.zeros(3))
    return rms(np.concatenate([now[0] - late[0], now[1] - late[1]], axis=1))


def one(seed: int) -> dict[str, object]:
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
    causal = [ContactCompensator(delay=d, gravity=GRAVITY) for d in DELAYS]
    causal_errs: list[list[np.ndarray]] = [[] for _ in DELAYS]
    for end in range(int(rec.pose_stamps[0]) + STEP, int(rec.pose_stamps[-1]), STEP):
        p1 = int(np.searchsorted(rec.pose_stamps, end))
        w1 = int(np.searchsorted(rec.wrench_stamps, end))
        pose = PoseBatch(rec.pose_stamps[p0:p1], rec.positions[p0:p1], rec.quaternions[p0:p1])
        wrench = WrenchBatch(rec.wrench_stamps[w0:w1], rec.forces[w0:w1], rec.torques[w0:w1])
        est = ident.estimate  # as the node: before this chunk's identification
        for comp, out in zip(causal, causal_errs, strict=True):
            comp.add_poses(*pose)
            if est is None or est.fit is None or not est.fit.ok or not wrench.stamps.size:
                continue
            c = comp.contact(
                *wrench, est.Z, sign=est.wrench_sign, time_offset=est.time_offset or 0.0
            )
            ok = np.isfinite(c).all(axis=1)
            F, M = sim.contact_wrench_at(contacts, (wrench.stamps[ok] - t0) / NS)
            out.append(c[ok] - np.concatenate([F, M], axis=1))
        ident.push(pose, wrench)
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
    curve = []
    for d, out in zip(DELAYS, causal_errs, strict=True):
        diff = np.concatenate(out)
        curve.append((*rms(diff), len(diff) / rec.wrench_stamps.size, *lag_floor(seed, rec, d)))
    return {
        'curve': curve,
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
    rows = [one(seed) for seed in SEEDS]
    print('contact_filter: smoothed')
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
    curves = np.array([r['curve'] for r in rows])  # (seeds, delays, 7)
    nf, nm = sim.NOISY.force, sim.NOISY.torque
    print(f'\ncontact_filter: causal, {len(SEEDS)} seeds (x = times the sensor noise)')
    print(
        'contact_delay | force RMS err mean (worst)   | torque RMS err mean (worst)      | '
        'wrenches | lag floor force, torque'
    )
    for i, d in enumerate(DELAYS):
        f, m, share = curves[:, i, 0], curves[:, i, 1], curves[:, i, 2]
        lf, lm = curves[:, i, 3].mean(), curves[:, i, 4].mean()
        print(
            f'{1e3 * d:8.1f} ms   | {f.mean():6.3f} N ({f.max():6.3f}) = {f.mean() / nf:5.2f}x | '
            f'{m.mean():.4f} N m ({m.max():.4f}) = {m.mean() / nm:5.2f}x | '
            f'{100 * share.mean():6.1f} % | {lf:.3f} N = {lf / nf:.2f}x, {lm:.4f} N m'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
