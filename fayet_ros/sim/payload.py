"""A payload on a robot's F/T sensor: under a sum-of-sines excitation (optionally switching
body part way through: a grasp, a release, a tool change), or moved stop-and-go."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters, box, composite, cylinder
from fayet_ros.core.rotations import rotation_vector_to_matrix
from fayet_ros.sim.dynamics import inverse_dynamics
from fayet_ros.sim.motions import MotionSamples, StopAndGo, SumOfSines, stop_and_go
from fayet_ros.sim.recording import Noise, Recording, record

__all__ = ['payload_body', 'payload_body_plus', 'payload_experiment', 'stop_and_go_experiment']


def payload_body() -> InertialParameters:
    """A 2 kg tool on a robot flange: a tilted block (1.5 kg) and an adapter cylinder (0.5 kg);
    the flange centre is A, z along the tool axis."""
    block = box(
        1.5,
        [0.1, 0.08, 0.06],
        center=[0.01, -0.02, 0.07],
        rotation=rotation_vector_to_matrix([0.2, 0.3, -0.1]),
    )
    return composite(block, cylinder(0.5, 0.04, 0.03, center=[0.0, 0.0, 0.015]))


#: The box grasped by :func:`payload_body_plus`: edges [m] and centre in B [m]
_GRASPED_SIZE = (0.06, 0.06, 0.04)
_GRASPED_CENTER = (0.02, 0.01, 0.11)


def payload_body_plus(
    extra: float = 0.5, body: InertialParameters | None = None
) -> InertialParameters:
    """The payload after a grasp: ``body`` (default :func:`payload_body`) and a homogeneous box
    of ``extra`` kg, 0.06 x 0.06 x 0.04 m, centred at (0.02, 0.01, 0.11) m in B (the default
    second body of a payload switch: "+0.5 kg grasped")."""
    if not extra > 0:
        raise ValueError(f'Expected an extra mass > 0 kg, got {extra}.')
    grasped = box(extra, _GRASPED_SIZE, center=_GRASPED_CENTER)
    return composite(payload_body() if body is None else body, grasped)


def payload_experiment(
    *,
    duration: float = 30.0,
    pose_rate: float = 200.0,
    wrench_rate: float = 1000.0,
    wrench_offset: float = 0.00037,
    gravity: ArrayLike,
    wrench_frame: str = 'body',
    noise: Noise = Noise(),
    rng: np.random.Generator,
    body: InertialParameters | None = None,
    switch: tuple[float, InertialParameters] | None = None,
) -> Recording:
    """A payload on a robot's F/T sensor under :meth:`SumOfSines.robot_excitation`.

    ``switch = (t_s, second)``: a payload switch (grasp, release, tool change) at ``t_s`` [s
    from the start, 0 < t_s < duration]: the wrench samples at ``t >= t_s`` are the inverse
    dynamics of ``second`` under the same motion, at once (no transient). The motion and the
    noise are those of the same seed without a switch; ``truth`` stays the first body and
    ``switch`` records the second.
    """
    first = payload_body() if body is None else body
    wrench_at: Callable[[MotionSamples], tuple[NDArray, NDArray]] | None = None
    if switch is not None:
        t_s, second = switch
        if not 0.0 < t_s < duration:
            raise ValueError(f'Expected a switch time in (0, {duration}) s, got {t_s}.')

        def switched(m: MotionSamples) -> tuple[NDArray, NDArray]:
            # the same computation as record's own for the first body (bit-for-bit before t_s)
            f1, m1 = inverse_dynamics(first, m, gravity)
            f2, m2 = inverse_dynamics(second, m, gravity)
            after = (m.t >= t_s)[:, None]
            return np.where(after, f2, f1), np.where(after, m2, m1)

        wrench_at = switched

    motion = SumOfSines.robot_excitation(rng)
    rec = record(
        first,
        motion.sample,
        duration=duration,
        pose_rate=pose_rate,
        wrench_rate=wrench_rate,
        gravity=gravity,
        wrench_frame=wrench_frame,
        wrench_offset=wrench_offset,
        noise=noise,
        rng=rng,
        wrench_at=wrench_at,
    )
    return rec if switch is None else replace(rec, switch=(float(switch[0]), switch[1]))


def stop_and_go_experiment(
    *,
    rate: float = 100.0,
    gravity: ArrayLike,
    wrench_frame: str = 'world',
    noise: Noise = Noise(),
    rng: np.random.Generator,
    body: InertialParameters | None = None,
    motion: StopAndGo | None = None,
) -> Recording:
    """A payload under :func:`stop_and_go` (default 4 moves, 9 s), pose and wrench sampled
    together at ``rate`` Hz, the wrench in W axes by default (a force plate)."""
    motion = stop_and_go(rng) if motion is None else motion
    return record(
        payload_body() if body is None else body,
        motion.sample,
        duration=motion.duration,
        pose_rate=rate,
        wrench_rate=rate,
        gravity=gravity,
        wrench_frame=wrench_frame,
        noise=noise,
        rng=rng,
    )
