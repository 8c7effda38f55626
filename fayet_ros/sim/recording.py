"""Sampled streams of a simulated motion: :func:`record` samples pose and wrench at
independent rates (the wrench grid offset from the pose grid), stamps them in integer
nanoseconds and adds seeded Gaussian noise (:class:`Noise`; the orientation's as a random
rotation vector; quaternion signs random, q and -q being the same pose)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.rotations import matrix_to_quaternion, rotation_vector_to_matrix
from fayet_ros.sim.dynamics import inverse_dynamics
from fayet_ros.sim.motions import MotionSamples

__all__ = ['Noise', 'NOISY', 'Recording', 'record', 'STAMP_ORIGIN_NS']


#: Recordings start at this stamp (2024-01-01T00:00:00Z) so that stamps look like real ones.
STAMP_ORIGIN_NS = 1_704_067_200_000_000_000


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the additive Gaussian measurement noise (0 = none)."""

    position: float = 0.0
    orientation: float = 0.0
    force: float = 0.0
    torque: float = 0.0


#: The noise of a typical setup (and of the bundled noisy bags): pose 0.1 mm / 1 mrad,
#: wrench 0.2 N / 0.01 N m.
NOISY = Noise(position=1e-4, orientation=1e-3, force=0.2, torque=0.01)


@dataclass(frozen=True)
class Recording:
    """Sampled streams: pose of B in W and the wrench, header stamps in ns."""

    pose_stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]  # (n, 4) x, y, z, w
    wrench_stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]
    wrench_frame: str
    truth: InertialParameters
    #: ``(t_s, second)``: from ``t_s`` [s from the start] on, the wrench is that of the body
    #: ``second`` (``truth`` is the body before); None: one body throughout
    switch: tuple[float, InertialParameters] | None = None


def record(
    body: InertialParameters,
    motion_at: Callable[[NDArray[np.float64]], MotionSamples],
    *,
    duration: float,
    pose_rate: float,
    wrench_rate: float,
    gravity: ArrayLike,
    wrench_frame: str = 'body',
    wrench_offset: float = 0.0,
    noise: Noise = Noise(),
    rng: np.random.Generator,
    wrench_at: Callable[[MotionSamples], tuple[NDArray, NDArray]] | None = None,
) -> Recording:
    """Sample ``motion_at(t) -> MotionSamples`` (t in s from the start) at both rates.

    The wrench grid is offset by ``wrench_offset`` [s] from the pose grid (unsynchronised
    sensors sharing one clock); stamps are ``STAMP_ORIGIN_NS`` + sample time. The wrench is
    the inverse dynamics of ``body`` (or ``wrench_at(motion)``, in B axes), given in B axes
    (``wrench_frame='body'``) or W axes (``'world'``).
    """
    if wrench_frame not in ('body', 'world'):
        raise ValueError(f"Expected wrench_frame 'body' or 'world', got {wrench_frame!r}.")
    t_pose = np.arange(int(np.floor(duration * pose_rate)) + 1) / pose_rate
    n_wrench = int(np.floor((duration - wrench_offset) * wrench_rate)) + 1
    t_wrench = wrench_offset + np.arange(n_wrench) / wrench_rate
    t_all, inverse = np.unique(np.concatenate([t_pose, t_wrench]), return_inverse=True)
    motion = motion_at(t_all)
    pose_idx, wrench_idx = inverse[: t_pose.size], inverse[t_pose.size :]

    if wrench_at is None:
        force_b, torque_b = inverse_dynamics(body, motion, gravity)
    else:
        force_b, torque_b = wrench_at(motion)
    force_b, torque_b = force_b[wrench_idx], torque_b[wrench_idx]
    if wrench_frame == 'world':
        R_w = motion.R[wrench_idx]
        force = (R_w @ force_b[..., None])[..., 0]
        torque = (R_w @ torque_b[..., None])[..., 0]
    else:
        force, torque = force_b, torque_b

    R = motion.R[pose_idx]
    positions = motion.T[pose_idx]
    if noise.orientation > 0:
        dphi = rng.normal(0.0, noise.orientation, size=(R.shape[0], 3))
        R = R @ rotation_vector_to_matrix(dphi)
    if noise.position > 0:
        positions = positions + rng.normal(0.0, noise.position, size=positions.shape)
    quats = matrix_to_quaternion(R)
    quats *= rng.choice([-1.0, 1.0], size=(quats.shape[0], 1))
    if noise.force > 0:
        force = force + rng.normal(0.0, noise.force, size=force.shape)
    if noise.torque > 0:
        torque = torque + rng.normal(0.0, noise.torque, size=torque.shape)

    def stamps(t: NDArray[np.float64]) -> NDArray[np.int64]:
        return STAMP_ORIGIN_NS + np.round(t * 1e9).astype(np.int64)

    return Recording(
        stamps(t_pose), positions, quats, stamps(t_wrench), force, torque, wrench_frame, body
    )
