"""A recording damaged the ways real streams are (:func:`damage`): bad values, zero stamps,
duplicates, late arrivals, dropouts, spikes and a jump back in time, each counted as
injected, so that the pipeline's counters can be checked against them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.sim.recording import Recording

__all__ = ['DamagedStreams', 'damage']


@dataclass(frozen=True)
class DamagedStreams:
    """A recording with the defects of real data, as message arrays in log (arrival) order.

    ``injected`` counts each defect as injected (messages affected, or events for ``jumps``
    and ``dropouts``).
    """

    pose_stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    pose_log: NDArray[np.int64]
    wrench_stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]
    wrench_log: NDArray[np.int64]
    injected: dict[str, int]


def damage(
    rec: Recording, rng: np.random.Generator, *, loop_seconds: float = 3.0
) -> DamagedStreams:
    """Damage a recording the ways real streams are damaged: NaN/Inf values, zero and
    unnormalised quaternions, zero stamps, duplicated messages, messages arriving out of
    order (up to 0.2 s late), dropouts (0.4 s of pose, 0.3 s of wrench), force spikes, and a
    jump back in time (the first ``loop_seconds`` replayed after the end, as a looped bag)."""
    ps, pos, quat = rec.pose_stamps.copy(), rec.positions.copy(), rec.quaternions.copy()
    ws, frc, trq = rec.wrench_stamps.copy(), rec.forces.copy(), rec.torques.copy()
    n_p, n_w = ps.size, ws.size
    t0 = ps[0]
    injected: dict[str, int] = {}

    def pick(n: int, k: int, keep: NDArray | None = None) -> NDArray:
        allowed = np.arange(n) if keep is None else np.flatnonzero(keep)
        return np.sort(rng.choice(allowed[10:-10], size=k, replace=False))

    # dropouts: delete spans
    t_p, t_w = (ps - t0) * 1e-9, (ws - t0) * 1e-9
    keep_p = ~((t_p > 12.0) & (t_p < 12.4))
    keep_w = ~((t_w > 20.0) & (t_w < 20.3))
    injected['dropouts'] = 2
    ps, pos, quat = ps[keep_p], pos[keep_p], quat[keep_p]
    ws, frc, trq = ws[keep_w], frc[keep_w], trq[keep_w]
    n_p, n_w = ps.size, ws.size
    # values
    i = pick(n_p, 20)
    pos[i[:10], rng.integers(0, 3, 10)] = np.nan
    quat[i[10:], rng.integers(0, 4, 10)] = np.inf
    injected['pose_nonfinite'] = 20
    i = pick(n_p, 10)
    quat[i] = 0.0
    injected['pose_zero_quaternion'] = 10
    i = pick(n_p, 100)
    quat[i] *= rng.uniform(0.5, 2.0, size=(100, 1))
    injected['pose_unnormalised'] = 100
    i = pick(n_w, 50)
    frc[i[:25], rng.integers(0, 3, 25)] = np.nan
    trq[i[25:], rng.integers(0, 3, 25)] = -np.inf
    injected['wrench_nonfinite'] = 50
    i = pick(n_w, 40)
    comp = rng.integers(0, 6, 40)
    spike = rng.choice([-1.0, 1.0], 40) * rng.uniform(30.0, 200.0, 40)
    for j, c, v in zip(i, comp, spike, strict=True):
        (frc if c < 3 else trq)[j, c % 3] += v if c < 3 else v / 20.0
    injected['wrench_spike'] = 40
    i = pick(n_p, 10)
    ps[i] = 0
    injected['pose_zero_stamp'] = 10
    i = pick(n_w, 30)
    ws[i] = 0
    injected['wrench_zero_stamp'] = 30
    # log times: arrival = stamp, some late by up to 0.2 s (out of order in the bag)
    log_p, log_w = ps.copy(), ws.copy()
    log_p[ps == 0] = t0
    log_w[ws == 0] = t0
    i = pick(n_p, 50)
    log_p[i] += rng.integers(20_000_000, 200_000_000, 50)
    j = pick(n_w, 200)
    log_w[j] += rng.integers(20_000_000, 200_000_000, 200)
    injected['pose_late'] = 50
    injected['wrench_late'] = 200
    # duplicated messages
    i = pick(n_p, 30)
    ps, pos, quat, log_p = (np.insert(a, i, a[i], axis=0) for a in (ps, pos, quat, log_p))
    j = pick(n_w, 100)
    ws, frc, trq, log_w = (np.insert(a, j, a[j], axis=0) for a in (ws, frc, trq, log_w))
    injected['pose_duplicate'] = 30
    injected['wrench_duplicate'] = 100
    # the looped bag: the first seconds again, original stamps, logged after the end
    loop_p = rec.pose_stamps < t0 + int(loop_seconds * 1e9)
    loop_w = rec.wrench_stamps < t0 + int(loop_seconds * 1e9)
    offset = max(log_p.max(), log_w.max()) + 10_000_000 - t0
    ps = np.concatenate([ps, rec.pose_stamps[loop_p]])
    pos = np.concatenate([pos, rec.positions[loop_p]])
    quat = np.concatenate([quat, rec.quaternions[loop_p]])
    log_p = np.concatenate([log_p, rec.pose_stamps[loop_p] + offset])
    ws = np.concatenate([ws, rec.wrench_stamps[loop_w]])
    frc = np.concatenate([frc, rec.forces[loop_w]])
    trq = np.concatenate([trq, rec.torques[loop_w]])
    log_w = np.concatenate([log_w, rec.wrench_stamps[loop_w] + offset])
    injected['jumps'] = 1
    op, ow = np.argsort(log_p, kind='stable'), np.argsort(log_w, kind='stable')
    return DamagedStreams(
        ps[op], pos[op], quat[op], log_p[op], ws[ow], frc[ow], trq[ow], log_w[ow], injected
    )
