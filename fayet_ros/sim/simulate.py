"""Analytic simulator: prescribed motions with exact derivatives, Newton–Euler dynamics.

Everything here is written independently of the Fayet form (:mod:`fayet_ros.core.fayet`) so that
each checks the other. Symbols (SI units):

- ``R`` (n, 3, 3) body B to world W; ``T`` (n, 3) position of A (origin of B) in W
- ``omega_b``, ``alpha_b`` (n, 3) angular velocity and acceleration in B axes;
  ``R^T R_d = omega_b×``, ``R^T R_dd = omega_b×^2 + alpha_b×``
- ``gravity`` (3,) gravitational acceleration in W
- wrench: F̃ (all external forces but gravity, applied TO the body) and its moment M̃(A)
  about A, in B axes (``frame='body'``) or W axes (``frame='world'``)

Newton–Euler about the reference point A, B axes (``u = R^T (T_dd - gravity)``,
``I_A = I_G + m (|c|^2 E - c c^T)``)::

    F = m (u + alpha × c + omega × (omega × c))
    M = I_A alpha + omega × (I_A omega) + m c × u

Two experiment kinds:

- :class:`SumOfSines` — prescribed excitation (robot payload): position and Z-Y-X Euler
  angles are sums of sines, every derivative analytic; the wrench is the inverse dynamics.
- :class:`StopAndGo` (:func:`stop_and_go`) — rest, then straight moves between poses with
  trapezoidal velocity profiles (abrupt changes of acceleration) and rests between them,
  as a robot's point-to-point program or a hand-placed body on a force plate.
- :func:`constant_force_motion` — the paper's section 5: a body initially at rest driven by a
  constant world force applied at A (no moment about A), integrated by ``solve_ivp`` (DOP853).

Sampling and noise: :func:`record` samples pose and wrench at independent rates (the wrench
sampling grid offset from the pose grid), stamps them in integer nanoseconds, and adds seeded
Gaussian noise: position [m], orientation (a random rotation vector of per-axis σ [rad]),
force [N], torque [N m]; quaternion signs are random (q and -q are the same pose).

Disturbances of the model: :func:`with_contacts` adds the wrench of external contacts
(:class:`Contact`, :func:`pushes`) to a recording's true wrench; ``payload_experiment(switch=...)``
changes the body part way through (a grasp, a release, a tool change).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.preprocess.preprocessor import (
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_vector_to_matrix,
)

__all__ = [
    'SumOfSines',
    'MotionSamples',
    'Noise',
    'NOISY',
    'Sensor',
    'measured',
    'Recording',
    'inverse_dynamics',
    'constant_force_motion',
    'Part',
    'Tool',
    'TOOLS',
    'record',
    'STAMP_ORIGIN_NS',
    'PAPER_FORCE_DIRECTION',
    'PAPER_FORCES',
    'paper_parallelepiped',
    'payload_body',
    'paper_experiment',
    'payload_experiment',
    'DamagedStreams',
    'damage',
    'light_tool_body',
    'needle_file_body',
    'StopAndGo',
    'stop_and_go',
    'stop_and_go_experiment',
    'quantise',
    'Contact',
    'CONTACT_RAMP',
    'contact_wrench_at',
    'with_contacts',
    'pushes',
    'payload_body_plus',
]

# Recordings start at this stamp (2024-01-01T00:00:00Z) so that stamps look like real ones.
STAMP_ORIGIN_NS = 1_704_067_200_000_000_000

_AXES = np.eye(3)


@dataclass(frozen=True)
class MotionSamples:
    """Exact kinematics at times ``t`` [s] (relative to the start of the recording)."""

    t: NDArray[np.float64]
    R: NDArray[np.float64]
    T: NDArray[np.float64]
    T_dd: NDArray[np.float64]
    omega_b: NDArray[np.float64]
    alpha_b: NDArray[np.float64]

    @property
    def R_dd(self) -> NDArray[np.float64]:
        """``R_dd = R (omega_b×^2 + alpha_b×)``."""
        from fayet_ros.core.fayet import skew

        W = skew(self.omega_b)
        return self.R @ (W @ W + skew(self.alpha_b))


def _sines(
    t: NDArray[np.float64],
    amplitudes: NDArray[np.float64],
    frequencies: NDArray[np.float64],
    phases: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    # x(t) = Σ_k a_k sin(w_k t + p_k) per axis; amplitudes etc. have shape (3, K)
    w = 2.0 * np.pi * frequencies
    arg = w[None] * t[:, None, None] + phases[None]  # (n, 3, K)
    s, c = np.sin(arg), np.cos(arg)
    x = (amplitudes * s).sum(-1)
    xd = (amplitudes * w * c).sum(-1)
    xdd = -(amplitudes * w**2 * s).sum(-1)
    return x, xd, xdd


def _axis_rotation(angle: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    # R(angle) = exp(angle e_axis×)
    return rotation_vector_to_matrix(angle[:, None] * _AXES[axis])


@dataclass(frozen=True)
class SumOfSines:
    """Excitation trajectory: ``T(t) = T0 + Σ a sin(2π f t + p)`` per axis, and the same for the
    Z-Y-X Euler angles (yaw, pitch, roll) of ``R(t) = Rz(yaw) Ry(pitch) Rx(roll)``.

    Each amplitude/frequency/phase array has shape (3, K): three axes, K sines each.
    """

    position_amplitudes: NDArray[np.float64]
    position_frequencies: NDArray[np.float64]
    position_phases: NDArray[np.float64]
    angle_amplitudes: NDArray[np.float64]
    angle_frequencies: NDArray[np.float64]
    angle_phases: NDArray[np.float64]
    origin: NDArray[np.float64] = field(default_factory=lambda: np.array([0.5, 0.0, 0.6]))

    @classmethod
    def robot_excitation(
        cls,
        rng: np.random.Generator,
        *,
        position_amplitude: float = 0.15,
        angle_amplitude: float = 1.0,
        base_frequency: float = 0.1,
        harmonics: int = 4,
    ) -> SumOfSines:
        """A typical payload-identification trajectory: each of the six axes a sum of
        ``harmonics`` sines at distinct multiples of ``base_frequency`` (up to about 1.5 Hz),
        random phases, the amplitude falling off as 1/k so accelerations stay bounded."""
        k = np.arange(1, 6 * harmonics + 1).reshape(harmonics, 6).T  # distinct per axis
        freqs = base_frequency * (k + 2)  # (6, harmonics)
        weights = 1.0 / np.arange(1, harmonics + 1)
        amps = weights / weights.sum()
        phases = rng.uniform(0.0, 2.0 * np.pi, size=(6, harmonics))
        return cls(
            position_amplitudes=np.tile(position_amplitude * amps, (3, 1)),
            position_frequencies=freqs[:3],
            position_phases=phases[:3],
            angle_amplitudes=np.tile(angle_amplitude * amps, (3, 1)),
            angle_frequencies=freqs[3:],
            angle_phases=phases[3:],
        )

    def sample(self, t: ArrayLike) -> MotionSamples:
        t = np.asarray(t, dtype=np.float64)
        p, _, p_dd = _sines(
            t, self.position_amplitudes, self.position_frequencies, self.position_phases
        )
        ang, ang_d, ang_dd = _sines(
            t, self.angle_amplitudes, self.angle_frequencies, self.angle_phases
        )
        # R = Rz(yaw) Ry(pitch) Rx(roll); angular velocity in B by composing the body rates of
        # each factor: omega_b = Rx^T Ry^T (yaw_d e_z) + Rx^T (pitch_d e_y) + roll_d e_x, and
        # alpha_b as its exact time derivative.
        yaw, pitch, roll = ang.T
        Rz, Ry, Rx = _axis_rotation(yaw, 2), _axis_rotation(pitch, 1), _axis_rotation(roll, 0)
        R = Rz @ Ry @ Rx
        yd, pd, rd = ang_d.T
        ydd, pdd, rdd = ang_dd.T
        RxT = np.swapaxes(Rx, 1, 2)
        RyT = np.swapaxes(Ry, 1, 2)
        ez, ey, ex = _AXES[2], _AXES[1], _AXES[0]
        v_z = RxT @ RyT @ ez  # e_z seen in B
        v_y = RxT @ ey
        omega_b = yd[:, None] * v_z + pd[:, None] * v_y + rd[:, None] * ex
        # d/dt (Rx^T Ry^T e_z) = -(roll_d e_x + Rx^T pitch_d e_y) × (Rx^T Ry^T e_z), and
        # d/dt (Rx^T e_y) = -(roll_d e_x) × (Rx^T e_y)  (for u = M^T e, d/dt u = -w × u with w
        # the body rate of the composed rotations M)
        w_zy = rd[:, None] * ex + pd[:, None] * v_y
        w_y = rd[:, None] * ex
        alpha_b = (
            ydd[:, None] * v_z
            + yd[:, None] * -np.cross(w_zy, v_z)
            + pdd[:, None] * v_y
            + pd[:, None] * -np.cross(w_y, v_y)
            + rdd[:, None] * ex
        )
        return MotionSamples(t, R, self.origin + p, p_dd, omega_b, alpha_b)


def inverse_dynamics(
    body: InertialParameters,
    motion: MotionSamples,
    gravity: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Newton–Euler: ``(force, torque)`` about A in B axes that produce ``motion``, (n, 3) each."""
    g = np.asarray(gravity, dtype=np.float64)
    m, c = body.mass, body.com
    I_A = body.inertia_about_origin
    Rt = np.swapaxes(motion.R, 1, 2)
    u = (Rt @ (motion.T_dd - g)[..., None])[..., 0]
    w, al = motion.omega_b, motion.alpha_b
    force = m * (u + np.cross(al, c) + np.cross(w, np.cross(w, c)))
    Iw = w @ I_A.T
    torque = al @ I_A.T + np.cross(w, Iw) + m * np.cross(c, u)
    return force, torque


def _quat_multiply(q: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
    # Hamilton product, scalar-last (x, y, z, w)
    qv, qw = q[..., :3], q[..., 3:]
    rv, rw = r[..., :3], r[..., 3:]
    v = qw * rv + rw * qv + np.cross(qv, rv)
    w = qw * rw - np.sum(qv * rv, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def constant_force_motion(
    body: InertialParameters,
    force_world: ArrayLike,
    t: ArrayLike,
    *,
    gravity: ArrayLike,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> MotionSamples:
    """Forward dynamics of the paper's experiment: the body starts at rest with B = W, and a
    constant world force ``force_world`` acts at A (zero moment about A)."""
    t = np.asarray(t, dtype=np.float64)
    F_w = np.asarray(force_world, dtype=np.float64)
    g = np.asarray(gravity, dtype=np.float64)
    m, c = body.mass, body.com
    I_A = body.inertia_about_origin
    c_x = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    # [m E, -m c×; m c×, I_A] [u; alpha] = [F - m w×(w×c); M - w×(I_A w)]
    A = np.block([[m * np.eye(3), -m * c_x], [m * c_x, I_A]])

    def accelerations(q: NDArray, w: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        R = quaternion_to_matrix(q)
        F_b = R.T @ F_w
        rhs = np.concatenate([F_b - m * np.cross(w, np.cross(w, c)), -np.cross(w, I_A @ w)])
        sol = np.linalg.solve(A, rhs)
        u, alpha = sol[:3], sol[3:]
        return R @ u + g, alpha, R

    def rhs(_t: float, y: NDArray) -> NDArray:
        v, q, w = y[3:6], y[6:10], y[10:13]
        T_dd, alpha, _ = accelerations(q, w)
        q_d = 0.5 * _quat_multiply(q, np.concatenate([w, [0.0]]))  # q_d = 1/2 q ⊗ (w_b, 0)
        return np.concatenate([v, T_dd, q_d, alpha])

    y0 = np.zeros(13)
    y0[9] = 1.0
    sol = solve_ivp(rhs, (0.0, float(t[-1])), y0, method='DOP853', t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f'Forward dynamics failed: {sol.message}')
    Y = sol.y.T
    q = Y[:, 6:10] / np.linalg.norm(Y[:, 6:10], axis=1, keepdims=True)
    T_dd = np.empty((t.size, 3))
    alpha = np.empty((t.size, 3))
    R = np.empty((t.size, 3, 3))
    for i in range(t.size):
        T_dd[i], alpha[i], R[i] = accelerations(q[i], Y[i, 10:13])
    return MotionSamples(t, R, Y[:, 0:3], T_dd, Y[:, 10:13], alpha)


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
    sensors sharing one clock); stamps are ``STAMP_ORIGIN_NS`` + sample time.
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


# ------------------------------------------------------------------ scenarios

#: Direction (in W) of the paper experiment's constant force at the corner A.
PAPER_FORCE_DIRECTION = np.array([0.6, -0.3, 1.0]) / np.linalg.norm([0.6, -0.3, 1.0])
#: Magnitudes [N] of the paper's five experiments ("only the magnitude of the force changes").
PAPER_FORCES = (1.0, 2.0, 3.0, 4.0, 5.0)


def paper_parallelepiped() -> InertialParameters:
    """The paper's section 5 body: homogeneous, 0.8 kg, edges 0.4, 0.3, 0.5 m, A at a corner."""
    from fayet_ros.core.inertia import box

    return box(0.8, [0.4, 0.3, 0.5], center=[0.2, 0.15, 0.25])


def payload_body() -> InertialParameters:
    """A 2 kg tool on a robot flange: a tilted block (1.5 kg) and an adapter cylinder (0.5 kg);
    the flange centre is A, z along the tool axis."""
    from fayet_ros.core.inertia import box, composite, cylinder

    block = box(
        1.5,
        [0.1, 0.08, 0.06],
        center=[0.01, -0.02, 0.07],
        rotation=rotation_vector_to_matrix([0.2, 0.3, -0.1]),
    )
    return composite(block, cylinder(0.5, 0.04, 0.03, center=[0.0, 0.0, 0.015]))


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


#: The box grasped by :func:`payload_body_plus`: edges [m] and centre in B [m]
_GRASPED_SIZE = (0.06, 0.06, 0.04)
_GRASPED_CENTER = (0.02, 0.01, 0.11)


def payload_body_plus(
    extra: float = 0.5, body: InertialParameters | None = None
) -> InertialParameters:
    """The payload after a grasp: ``body`` (default :func:`payload_body`) and a homogeneous box
    of ``extra`` kg, 0.06 x 0.06 x 0.04 m, centred at (0.02, 0.01, 0.11) m in B (the default
    second body of a payload switch: "+0.5 kg grasped")."""
    from fayet_ros.core.inertia import box, composite

    if not extra > 0:
        raise ValueError(f'Expected an extra mass > 0 kg, got {extra}.')
    grasped = box(extra, _GRASPED_SIZE, center=_GRASPED_CENTER)
    return composite(payload_body() if body is None else body, grasped)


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


def light_tool_body() -> InertialParameters:
    """A light, slender tool: 10 g, 0.15 x 0.02 x 0.001 m, gripped 2 cm from one end."""
    from fayet_ros.core.inertia import box

    return box(0.010, [0.15, 0.02, 0.001], center=[0.055, 0.0, 0.01])


def needle_file_body() -> InertialParameters:
    """A 20 g needle file, 0.16 x 0.006 x 0.0025 m of steel, held near its tang."""
    from fayet_ros.core.inertia import box

    return box(0.020, [0.16, 0.006, 0.0025], center=[0.06, 0.0, 0.012])


# ------------------------------------------------------------------ stop and go


def _trapezoid(tau: NDArray[np.float64], duration: float, ramp: float) -> tuple[NDArray, ...]:
    """Path parameter s(tau) from 0 to 1 over ``duration`` with a trapezoidal velocity: constant
    acceleration ``a`` for ``ramp`` s, cruise at ``v``, constant deceleration for ``ramp`` s;
    ``v = 1 / (duration - ramp)``, ``a = v / ramp``. s = 0 before, 1 after. Returns s, s_d, s_dd.
    """
    v = 1.0 / (duration - ramp)
    a = v / ramp
    tau = np.clip(tau, 0.0, duration)
    u = duration - tau
    accel, decel = tau < ramp, u < ramp
    # s = a tau^2 / 2 (ramp up); a ramp^2 / 2 + v (tau - ramp) (cruise); 1 - a u^2 / 2 (down)
    s = np.where(
        accel,
        0.5 * a * tau**2,
        np.where(decel, 1.0 - 0.5 * a * u**2, 0.5 * a * ramp**2 + v * (tau - ramp)),
    )
    s_d = np.where(accel, a * tau, np.where(decel, a * u, v))
    moving = (tau > 0.0) & (tau < duration)
    s_dd = np.where(moving, np.where(accel, a, np.where(decel, -a, 0.0)), 0.0)
    return s, s_d, s_dd


@dataclass(frozen=True)
class StopAndGo:
    """Point-to-point motion: at rest for ``initial_rest`` s, then move k (k = 0 .. K-1) takes
    ``move_time`` s and is followed by ``rest_time`` s at rest.

    Move k translates A by ``translations[k]`` (W axes, [m]) and rotates B by
    ``rotations[k]`` (rotation vector in B axes at the start of the move, [rad]), both along a
    straight path ``s(t)`` with a trapezoidal velocity (:func:`_trapezoid`, ramps of
    ``ramp_time`` s): ``T = T_k + s ΔT_k``, ``R = R_k exp(s φ_k×)``, so that
    ``omega_b = s_d φ_k``, ``alpha_b = s_dd φ_k``, ``T_dd = s_dd ΔT_k`` exactly. The
    acceleration jumps at the start and end of each ramp.
    """

    translations: NDArray[np.float64]  # (K, 3)
    rotations: NDArray[np.float64]  # (K, 3)
    move_time: float = 1.0
    ramp_time: float = 0.25
    rest_time: float = 0.5
    initial_rest: float = 1.0
    origin: NDArray[np.float64] = field(default_factory=lambda: np.array([0.5, 0.0, 0.6]))

    @property
    def duration(self) -> float:
        """From the start to the end of the rest after the last move [s]."""
        return self.initial_rest + len(self.translations) * (self.move_time + self.rest_time)

    def _starts(self) -> tuple[NDArray, NDArray, NDArray]:
        # start time, position and orientation of every move
        K = len(self.translations)
        t = self.initial_rest + np.arange(K) * (self.move_time + self.rest_time)
        T = self.origin + np.concatenate([np.zeros((1, 3)), np.cumsum(self.translations, 0)])
        R = [np.eye(3)]
        for phi in self.rotations:
            R.append(R[-1] @ rotation_vector_to_matrix(phi))  # R_{k+1} = R_k exp(φ_k×)
        return t, T[:K], np.array(R[:K])

    def sample(self, t: ArrayLike) -> MotionSamples:
        ta = np.asarray(t, dtype=np.float64)
        starts, T0, R0 = self._starts()
        k = np.clip(np.searchsorted(starts, ta, 'right') - 1, 0, starts.size - 1)
        s, s_d, s_dd = _trapezoid(ta - starts[k], self.move_time, self.ramp_time)
        dT, phi = self.translations[k], self.rotations[k]
        R = R0[k] @ rotation_vector_to_matrix(s[:, None] * phi)
        return MotionSamples(
            ta,
            R,
            T0[k] + s[:, None] * dT,
            s_dd[:, None] * dT,
            s_d[:, None] * phi,
            s_dd[:, None] * phi,
        )


def stop_and_go(
    rng: np.random.Generator,
    *,
    moves: int = 4,
    distance: float = 0.1,
    angle: float = 1.5,
    move_time: float = 1.5,
    ramp_time: float = 0.6,
    rest_time: float = 0.5,
    initial_rest: float = 1.0,
    turns: str = 'body',
) -> StopAndGo:
    """A point-to-point program of ``moves`` moves: each translates by ``distance`` m in a
    random direction and rotates by ``angle`` rad about a principal axis of B (x, y, z in
    turn, random sign) tilted by a random rotation of up to 0.3 rad, so the moves excite all
    ten parameters. The defaults last 9 s (901 samples at 100 Hz): 1 s at rest, then four
    moves of 1.5 s (0.6 s ramps), each followed by 0.5 s at rest.

    ``turns='world'``: each turn about an axis of W instead (x, y, z in turn, the same random
    sign, untilted), as a robot jogged axis by axis turns a tool: channels of the wrench stay
    exactly constant through a move, others start from exactly constant readings."""
    directions = rng.normal(size=(moves, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    axes = _AXES[np.arange(moves) % 3] * rng.choice([-1.0, 1.0], size=(moves, 1))
    tilt = rotation_vector_to_matrix(rng.uniform(-0.3, 0.3, size=(moves, 3)))
    if turns == 'body':
        rotations = angle * (tilt @ axes[..., None])[..., 0]
    elif turns == 'world':  # the rotation vector in B at the start of the move: R_k^T axis
        R, turned = np.eye(3), []
        for axis in axes:
            turned.append(angle * R.T @ axis)
            R = R @ rotation_vector_to_matrix(turned[-1])
        rotations = np.array(turned)
    else:
        raise ValueError(f"Expected turns 'body' or 'world', got {turns!r}.")
    return StopAndGo(
        distance * directions,
        rotations,
        move_time=move_time,
        ramp_time=ramp_time,
        rest_time=rest_time,
        initial_rest=initial_rest,
    )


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


def quantise(rec: Recording, *, force_step: float, torque_step: float) -> Recording:
    """The recording with its wrench rounded to multiples of ``force_step`` [N] and
    ``torque_step`` [N m] (an ADC's resolution): ``F_q = step · round(F / step)``."""
    if not (force_step > 0 and torque_step > 0):
        raise ValueError(
            f'Expected force_step and torque_step > 0, got {force_step}, {torque_step}.'
        )
    return replace(
        rec,
        forces=force_step * np.round(rec.forces / force_step),
        torques=torque_step * np.round(rec.torques / torque_step),
    )


@dataclass(frozen=True)
class Sensor:
    """What a real F/T sensor does to the wrench it measures (applied by :func:`measured`).

    - ``bias_force`` [N], ``bias_torque`` [N m] (3,): a constant offset in the sensor's axes
      (the recorded wrench's), as an un-zeroed sensor reads; ``drift_force`` [N/s] and
      ``drift_torque`` [N m/s]: a slow linear change of it (temperature)
    - ``reaction``: the sensor reports the load on itself (the reaction), the sign of most
      F/T sensors: recorded = -(wrench on the body) + offset
    - ``stamp_offset`` [s]: added to the wrench stamps (a sensor whose stamps are late: > 0)
    """

    bias_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reaction: bool = False
    stamp_offset: float = 0.0

    def bias_at(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(force, torque) offsets (n, 3) at times t [s from the start of the recording]."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        force = np.asarray(self.bias_force) + t * np.asarray(self.drift_force)
        torque = np.asarray(self.bias_torque) + t * np.asarray(self.drift_torque)
        return force, torque


def measured(rec: Recording, sensor: Sensor) -> Recording:
    """The recording as ``sensor`` reports it: sign, offset (and drift), stamp offset."""
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) * 1e-9
    b_F, b_M = sensor.bias_at(t)
    sign = -1.0 if sensor.reaction else 1.0
    shift = int(round(sensor.stamp_offset * 1e9))
    return replace(
        rec,
        wrench_stamps=rec.wrench_stamps + shift,
        forces=sign * rec.forces + b_F,
        torques=sign * rec.torques + b_M,
    )


# ------------------------------------------------------------------ contacts

#: Length [s] of each raised-cosine ramp of a contact (up and down; a quarter of the
#: contact's duration when that is shorter)
CONTACT_RAMP = 0.1
#: :func:`pushes` places its pushes between these fractions of the recording's duration
#: (none in the first 20 %: an estimator converges first; the end is quiet again)
_PUSHES_FROM, _PUSHES_TO = 0.2, 0.9


@dataclass(frozen=True)
class Contact:
    """An external wrench on the body for ``duration`` s from ``start`` s (from the first wrench
    sample): something pushing on it, a collision, a hand.

    ``force`` [N] and ``torque`` [N m, about A] are in the axes and the sign convention of the
    :class:`Recording`'s wrench (B axes for ``wrench_frame='body'``, W axes for ``'world'``;
    the wrench on the body): they are added to its forces and torques, before a sensor model
    (:func:`measured`: a reaction sensor reports the contact negated). The profile
    (:meth:`profile`) ramps up and down as raised cosines and is full in between.
    """

    start: float
    duration: float
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f'Expected a contact duration > 0 s, got {self.duration}.')

    @property
    def ramp(self) -> float:
        """Length [s] of each ramp: :data:`CONTACT_RAMP`, or a quarter of the duration."""
        return min(CONTACT_RAMP, 0.25 * self.duration)

    def profile(self, t: ArrayLike) -> NDArray[np.float64]:
        """The contact's fraction (0 .. 1) at times ``t`` [s]: 0 outside [start, start +
        duration), ``(1 - cos(π τ / r)) / 2`` over the ramps (τ the time from the nearer end,
        r :attr:`ramp`), 1 in between; its integral is ``duration - ramp`` [s]."""
        tau = np.asarray(t, dtype=np.float64) - self.start
        r = self.ramp
        edge = np.minimum(tau, self.duration - tau)  # time from the nearer end
        s = np.where(edge < r, 0.5 * (1.0 - np.cos(np.pi * np.clip(edge, 0.0, r) / r)), 1.0)
        return np.where((tau >= 0.0) & (tau < self.duration), s, 0.0)


def contact_wrench_at(
    contacts: Sequence[Contact], t: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The summed wrench of ``contacts`` at times ``t`` [s from the first wrench sample]:
    ``(forces [N], torques [N m])``, (n, 3) each (what :func:`with_contacts` adds)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    force, torque = np.zeros((t.size, 3)), np.zeros((t.size, 3))
    for c in contacts:
        s = c.profile(t)[:, None]
        force += s * np.asarray(c.force, dtype=np.float64)
        torque += s * np.asarray(c.torque, dtype=np.float64)
    return force, torque


def with_contacts(rec: Recording, contacts: Sequence[Contact]) -> Recording:
    """The recording with the wrench of ``contacts`` added to its wrench samples, at their times
    from the first wrench stamp (as :func:`measured` counts them); nothing else changes.

    The contact is part of the true wrench: apply this before :func:`measured` (the sensor's
    sign, offset and stamp offset then act on it as on the rest).
    """
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) * 1e-9
    force, torque = contact_wrench_at(contacts, t)
    return replace(rec, forces=rec.forces + force, torques=rec.torques + torque)


def pushes(
    duration: float,
    rng: np.random.Generator,
    n: int = 3,
    length: float = 1.5,
    low: float = 5.0,
    high: float = 15.0,
) -> tuple[Contact, ...]:
    """``n`` pushes of ``length`` s each on a recording of ``duration`` s: forces of a random
    magnitude in [low, high] N in random directions, no torque about A. The span from 20 % to
    90 % of the duration is cut into ``n`` equal slots, one push at a random place in each, so
    they never overlap and none comes in the first 20 % (an estimator converges first)."""
    if n < 1 or not length > 0 or not 0 <= low <= high:
        raise ValueError(
            f'Expected n >= 1, length > 0 and 0 <= low <= high, got {n}, {length}, {low}, {high}.'
        )
    slot = (_PUSHES_TO - _PUSHES_FROM) * duration / n
    if slot < length:
        raise ValueError(
            f'{n} pushes of {length} s do not fit in {_PUSHES_TO - _PUSHES_FROM:.0%} of a '
            f'{duration} s recording.'
        )
    starts = _PUSHES_FROM * duration + slot * np.arange(n) + rng.uniform(0.0, slot - length, n)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    forces = rng.uniform(low, high, size=(n, 1)) * directions
    return tuple(
        Contact(float(t0), float(length), (float(f[0]), float(f[1]), float(f[2])))
        for t0, f in zip(starts, forces, strict=True)
    )


# ------------------------------------------------------------------ tools of several materials


@dataclass(frozen=True)
class Part:
    """A homogeneous part of a tool: a box of edges ``size`` (m) or, with ``radius``, a
    cylinder of that radius and length ``size[0]`` along the B axis ``axis`` (0, 1, 2),
    centred at ``center`` (B, m), of ``density`` [kg/m^3]."""

    size: tuple[float, float, float]
    center: tuple[float, float, float]
    density: float
    radius: float = 0.0
    axis: int = 2

    @property
    def volume(self) -> float:
        if self.radius > 0:
            return float(np.pi * self.radius**2 * self.size[0])
        return float(np.prod(self.size))

    def _rotation(self) -> NDArray[np.float64]:
        # the cylinder's own z along B's axis
        return np.eye(3)[:, [(self.axis + 1) % 3, (self.axis + 2) % 3, self.axis]]

    def body(self, density: float | None = None) -> InertialParameters:
        """The part as a rigid body (at its own density, or at ``density``)."""
        from fayet_ros.core.inertia import box, cylinder

        m = (self.density if density is None else density) * self.volume
        if self.radius > 0:
            return cylinder(
                m, self.radius, self.size[0], center=self.center, rotation=self._rotation()
            )
        return box(m, self.size, center=self.center)

    def mesh(self, sections: int = 48) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """A closed triangle mesh of the part, outward normals (a cylinder as a prism of
        ``sections`` sides, of the cylinder's cross-section area)."""
        c = np.asarray(self.center, dtype=np.float64)
        if self.radius <= 0:
            corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
            V = c + 0.5 * corners * np.asarray(self.size)
            F = np.array([
                [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
            ])  # fmt: skip
            return V, F
        n = sections
        # the polygon's area equals the circle's: r' = r sqrt(2 pi / (n sin(2 pi / n)))
        r = self.radius * np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
        a = 2 * np.pi * np.arange(n) / n
        h = 0.5 * self.size[0]
        ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        local = np.concatenate([
            np.c_[ring, np.full(n, -h)], np.c_[ring, np.full(n, h)], [[0, 0, -h], [0, 0, h]]
        ])  # fmt: skip
        V = c + local @ self._rotation().T
        i = np.arange(n)
        j = (i + 1) % n
        F = np.concatenate([
            np.c_[i, j, n + j], np.c_[i, n + j, n + i],  # sides
            np.c_[np.full(n, 2 * n), j, i],  # bottom (z = -h), facing -z
            np.c_[np.full(n, 2 * n + 1), n + i, n + j],  # top, facing +z
        ])  # fmt: skip
        return V, F


@dataclass(frozen=True)
class Tool:
    """A tool made of homogeneous parts that do not overlap (a multi-material tool when their
    densities differ); B is the gripper's frame."""

    name: str
    parts: tuple[Part, ...]

    @property
    def body(self) -> InertialParameters:
        """The true body: each part at its own density."""
        from fayet_ros.core.inertia import composite

        return composite(*(p.body() for p in self.parts))

    @property
    def uniform(self) -> InertialParameters:
        """The same shape at one uniform density and the same mass (what a mesh prior at
        uniform density, scaled to the mass, is)."""
        from fayet_ros.core.inertia import composite

        body = self.body
        density = body.mass / sum(p.volume for p in self.parts)
        return composite(*(p.body(density) for p in self.parts))

    @property
    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(min, max) corners of the tool's axis-aligned box in B [m]."""
        V = np.concatenate([p.mesh()[0] for p in self.parts])
        return V.min(axis=0), V.max(axis=0)

    def mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The parts' meshes joined into one closed mesh (vertices, triangles)."""
        Vs, Fs, offset = [], [], 0
        for p in self.parts:
            V, F = p.mesh()
            Vs.append(V)
            Fs.append(F + offset)
            offset += len(V)
        return np.concatenate(Vs), np.concatenate(Fs)


_STEEL, _ALU, _WOOD, _PLASTIC, _RUBBER = 7850.0, 2700.0, 700.0, 1200.0, 1100.0
#: Light, slender tools, held at one end (B: the gripper), and multi-material tools whose
#: uniform-density prior is wrong by 10-30 % (the inertia about the COM, Frobenius).
TOOLS = (
    Tool('ruler', (Part((0.15, 0.025, 0.002), (0.065, 0.0, 0.005), _PLASTIC),)),
    Tool('needle_file', (Part((0.16, 0.006, 0.0025), (0.06, 0.0, 0.012), _STEEL),)),
    Tool(
        'allen_key',
        (
            Part((0.10, 0.0, 0.0), (0.04, 0.0, 0.01), _STEEL, radius=0.0063, axis=0),
            Part((0.035, 0.0, 0.0), (0.0963, 0.0, 0.0337), _STEEL, radius=0.0063, axis=2),
        ),
    ),  # fmt: skip
    Tool('spatula', (Part((0.20, 0.03, 0.002), (0.09, 0.0, 0.01), _STEEL),)),
    Tool(
        'screwdriver',
        (
            Part((0.09, 0.0, 0.0), (0.025, 0.0, 0.0), _PLASTIC, radius=0.012, axis=0),
            Part((0.10, 0.0, 0.0), (0.12, 0.0, 0.0), _ALU, radius=0.003, axis=0),
        ),
    ),  # fmt: skip
    Tool(
        'putty_knife',
        (
            Part((0.10, 0.022, 0.016), (0.03, 0.0, 0.0), _PLASTIC),
            Part((0.15, 0.03, 0.002), (0.155, 0.0, 0.0), _ALU),
        ),
    ),  # fmt: skip
    Tool(
        'mallet',
        (
            Part((0.22, 0.0, 0.0), (0.08, 0.0, 0.0), _WOOD, radius=0.012, axis=0),
            Part((0.08, 0.0, 0.0), (0.215, 0.0, 0.0), _RUBBER, radius=0.022, axis=1),
        ),
    ),  # fmt: skip
    Tool(
        'brush',
        (
            Part((0.16, 0.0, 0.0), (0.06, 0.0, 0.0), _WOOD, radius=0.007, axis=0),
            Part((0.02, 0.022, 0.008), (0.15, 0.0, 0.0), _ALU),
            Part((0.04, 0.022, 0.008), (0.18, 0.0, 0.0), 300.0),
        ),
    ),  # fmt: skip
)
