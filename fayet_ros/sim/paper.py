"""The paper's experiment (section 5): a homogeneous parallelepiped at rest, then pushed by a
constant force at its corner A, for five magnitudes of the force."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.sim.dynamics import constant_force_motion
from fayet_ros.sim.motions import MotionSamples
from fayet_ros.sim.recording import Noise, Recording, record

__all__ = ['PAPER_FORCE_DIRECTION', 'PAPER_FORCES', 'paper_parallelepiped', 'paper_experiment']


#: Direction (in W) of the paper experiment's constant force at the corner A.
PAPER_FORCE_DIRECTION = np.array([0.6, -0.3, 1.0]) / np.linalg.norm([0.6, -0.3, 1.0])


#: Magnitudes [N] of the paper's five experiments ("only the magnitude of the force changes").
PAPER_FORCES = (1.0, 2.0, 3.0, 4.0, 5.0)


def paper_parallelepiped() -> InertialParameters:
    """The paper's section 5 body: homogeneous, 0.8 kg, edges 0.4, 0.3, 0.5 m, A at a corner."""
    return box(0.8, [0.4, 0.3, 0.5], center=[0.2, 0.15, 0.25])


def paper_experiment(
    force: float,
    *,
    duration: float = 1.0,
    rate: float = 1000.0,
    gravity: ArrayLike,
    wrench_frame: str = 'body',
    noise: Noise = Noise(),
    rng: np.random.Generator,
) -> Recording:
    """One of the paper's experiments: the parallelepiped at rest, then a constant force of
    ``force`` newtons along :data:`PAPER_FORCE_DIRECTION` at A; pose and wrench at ``rate``."""
    body = paper_parallelepiped()
    F_w = force * PAPER_FORCE_DIRECTION
    g = np.asarray(gravity, dtype=np.float64)

    def motion_at(t: NDArray[np.float64]) -> MotionSamples:
        return constant_force_motion(body, F_w, t, gravity=g)

    def wrench_at(m: MotionSamples) -> tuple[NDArray, NDArray]:
        # the applied force in B; its moment about A, where it acts, is zero
        return np.swapaxes(m.R, 1, 2) @ F_w, np.zeros((m.t.size, 3))

    return record(
        body,
        motion_at,
        duration=duration,
        pose_rate=rate,
        wrench_rate=rate,
        gravity=g,
        wrench_frame=wrench_frame,
        noise=noise,
        rng=rng,
        wrench_at=wrench_at,
    )
