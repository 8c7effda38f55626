"""Spike-gate losses on noise-free stop-and-go recordings (sim.stop_and_go_experiment).

Usage: python scripts/stop_and_go_report.py

For turns about tilted body axes and about world axes (``turns='world'``), the wrench in
body and in world axes, exact or quantised (fine: 0.01 N / 0.0005 N m, coarse: 0.1 N /
0.005 N m), rests of 0.5 s and 3 s between the moves, seeds 7 and 8, pose and wrench at
100 Hz, fed whole (offline) and 10 samples a step (as a node is fed): the wrench samples the
spike gate rejects and the inertia error of the identification, with the gate on (default
settings) and off (``spike_gate=0``). A gate that tells moves from spikes loses nothing, and
then both columns agree.
"""

from __future__ import annotations

from itertools import product

import numpy as np

from fayet_ros import sim
from fayet_ros.core import estimator
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings

GRAVITY = (0.0, 0.0, -9.81)
QUANTA = {'exact': None, 'fine': (0.01, 0.0005), 'coarse': (0.1, 0.005)}


def identify(
    rec: sim.Recording, settings: PreprocessSettings, step: int | None
) -> tuple[float, int, int]:
    """Inertia error (Frobenius, relative), samples used, wrench samples rejected as spikes;
    ``step``: samples per call (None: all at once)."""
    pre = Preprocessor(settings)
    est = estimator.Estimator()
    n = rec.pose_stamps.size
    size = step or n
    outs = []
    for a in range(0, n, size):
        b = a + size
        pre.push_poses(rec.pose_stamps[a:b], rec.positions[a:b], rec.quaternions[a:b])
        pre.push_wrenches(rec.wrench_stamps[a:b], rec.forces[a:b], rec.torques[a:b])
        outs.append(pre.step())
    outs.append(pre.finish())
    for out in outs:
        est.update(out.Psi, out.Gamma, out.weights)
    est.solve()
    p, truth = est.parameters, rec.truth
    err = float(np.linalg.norm(p.inertia - truth.inertia) / np.linalg.norm(truth.inertia))
    return err, est.sums.count, pre.rejected['wrench_spike']


def main() -> int:
    print('turns  frame  quanta  rest  seed  wrench  fed    spikes  inertia error (gate on / off)')
    total = 0
    for turns, frame, label, rest, seed, step in product(
        ('body', 'world'), ('body', 'world'), QUANTA, (0.5, 3.0), (7, 8), (None, 10)
    ):
        q = QUANTA[label]
        motion = sim.stop_and_go(np.random.default_rng(seed), rest_time=rest, turns=turns)
        rec = sim.stop_and_go_experiment(
            gravity=GRAVITY,
            wrench_frame=frame,
            rng=np.random.default_rng(seed),
            motion=motion,
        )
        if q is not None:
            rec = sim.quantise(rec, force_step=q[0], torque_step=q[1])
        on = identify(rec, PreprocessSettings(wrench_frame=frame), step)
        off = identify(rec, PreprocessSettings(wrench_frame=frame, spike_gate=0.0), step)
        total += on[2]
        fed = 'whole' if step is None else f'{step}/step'
        print(
            f'{turns:5s}  {frame:5s}  {label:6s}  {rest:4.1f}  {seed:4d}  '
            f'{rec.wrench_stamps.size:6d}  {fed:7s}  {on[2]:5d}  '
            f'{100 * on[0]:.3f} % / {100 * off[0]:.3f} %'
            f'  (samples {on[1]} / {off[1]})',
            flush=True,
        )
    print(f'rejected as spikes in all: {total}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
