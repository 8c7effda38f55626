"""The arm scenario: a UR5e carrying a payload on a wrist F/T sensor, as a robot stack records
it (joint states, the URDF, the sensor's wrench; or /tf and /tf_static).

The arm's kinematics here are the manufacturer's published Denavit–Hartenberg parameters of
the UR5e (standard DH, ``A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``), computed by a forward
recursion written independently of :mod:`fayet_ros.robot.model`, so that each checks the other;
:func:`urdf_text` writes the same arm as a URDF the way ``ur_description`` does (joint origins
with xyz/rpy, REP-103 ``base_link``, the DH base as ``base``, the DH flange as ``tool0``).

Symbols (SI units, world frame W = the URDF root ``world``, z up):

- ``q``, ``qd``, ``qdd`` (n, 6): joint positions [rad], velocities, accelerations
- excitation (Swevers' finite Fourier series, the standard one in robot identification), per
  joint i: ``q_i(t) = q0_i + Σ_l (a_il / (l ω_f)) sin(l ω_f t) - (b_il / (l ω_f)) cos(l ω_f t)``
  with exact derivatives, ``ω_f = 2π f_base``, l = 1..L
- DH frame i (i = 0..6): origin ``o_i``, axes ``R_i``; joint i turns about ``z_{i-1}``;
  forward recursion (all joints revolute)::

      ω_i = ω_{i-1} + qd_i z_{i-1}
      α_i = α_{i-1} + qdd_i z_{i-1} + ω_{i-1} × qd_i z_{i-1}
      a_i = a_{i-1} + α_i × r_i + ω_i × (ω_i × r_i),   r_i = o_i - o_{i-1}

- S: the sensor's measuring frame, fixed to ``tool0`` (DH frame 6) by ``X_6_S`` (an offset and
  a rotation); the payload is the body, its reference point A the origin of S; its wrench in S
  axes comes from Newton–Euler (:func:`fayet_ros.sim.dynamics.inverse_dynamics`), then what the
  sensor does to it (:class:`fayet_ros.sim.sensor.Sensor`: sign, bias and drift in S axes,
  stamp offset), noise and the converter's resolution
- stamp offset (``Sensor.stamp_offset``): the wrench's header stamps are its sampling times
  plus it (> 0: stamped late), as when the sensor's clock or driver lags the robot's

No ROS here; the recording is written by :mod:`fayet_ros.bag.robot_messages`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.bag.arrays import JointStates
from fayet_ros.core.inertia import InertialParameters, box, composite, cylinder
from fayet_ros.core.rotations import matrix_to_quaternion, rotation_vector_to_matrix
from fayet_ros.robot.model import RobotModel
from fayet_ros.sim.contacts import Contact, contact_wrench_at
from fayet_ros.sim.dynamics import inverse_dynamics
from fayet_ros.sim.motions import MotionSamples
from fayet_ros.sim.recording import STAMP_ORIGIN_NS
from fayet_ros.sim.sensor import Sensor

__all__ = [
    'UR5E_DH',
    'JOINT_NAMES',
    'WORLD',
    'SENSOR',
    'ArmSetup',
    'FourierTrajectory',
    'JointMotion',
    'SplineTrajectory',
    'ArmRecording',
    'ArmNoise',
    'ARM_NOISY',
    'ARM_SENSOR',
    'urdf_text',
    'dh_transforms',
    'sensor_motion',
    'arm_payload',
    'arm_experiment',
    'tf_of_joint_states',
]

#: UR5e standard DH parameters as published by Universal Robots: d [m], a [m], alpha [rad].
UR5E_DH = {
    'd': (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    'a': (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    'alpha': (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
}
JOINT_NAMES = (
    'shoulder_pan_joint',
    'shoulder_lift_joint',
    'elbow_joint',
    'wrist_1_joint',
    'wrist_2_joint',
    'wrist_3_joint',
)
WORLD = 'world'
SENSOR = 'ft_sensor'
_LINKS = ('shoulder_link', 'upper_arm_link', 'forearm_link', 'wrist_1_link', 'wrist_2_link',
          'wrist_3_link')  # fmt: skip


def _rz(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    return rotation_vector_to_matrix(np.asarray(angle)[..., None] * np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class ArmSetup:
    """Where the arm stands and how the sensor is mounted.

    ``mount_xyz``, ``mount_yaw``: ``base_link`` in W (upright, turned by yaw [rad]);
    ``sensor_xyz`` [m], ``sensor_rotation`` (rotation vector [rad]): S in ``tool0``."""

    mount_xyz: tuple[float, float, float] = (0.3, -0.2, 0.75)
    mount_yaw: float = 0.4
    sensor_xyz: tuple[float, float, float] = (0.004, -0.003, 0.0375)
    sensor_rotation: tuple[float, float, float] = (0.05, -0.08, 0.6)

    def world_to_dh_base(self) -> NDArray[np.float64]:
        """``X_W_0``: the DH base frame (``base``) in W: ``base_link`` in W, then Rz(π)."""
        X = np.eye(4)
        X[:3, :3] = _rz(np.array(self.mount_yaw + np.pi))
        X[:3, 3] = self.mount_xyz
        return X

    def tool_to_sensor(self) -> NDArray[np.float64]:
        """``X_6_S``: the sensor frame in ``tool0`` (DH frame 6)."""
        X = np.eye(4)
        X[:3, :3] = rotation_vector_to_matrix(self.sensor_rotation)
        X[:3, 3] = self.sensor_xyz
        return X


def _rpy_of(R: NDArray[np.float64]) -> tuple[float, float, float]:
    """URDF rpy of a rotation matrix (R = Rz(y) Ry(p) Rx(r)), away from pitch ±π/2."""
    pitch = float(np.arcsin(-np.clip(R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def urdf_text(setup: ArmSetup = ArmSetup()) -> str:
    """The arm as a URDF (kinematics only, no meshes): ``world`` → ``base_link`` → the six
    UR joints with ur_description's origins → ``tool0`` → the sensor frame ``ft_sensor``.

    The joint origins are the DH parameters written the way ur_description's kinematics
    files write them: shoulder (0, 0, d1), upper arm rpy (π/2, 0, 0), forearm (a2, 0, 0),
    wrist 1 (a3, 0, d4), wrist 2 (0, -d5, 0) rpy (π/2, 0, 0), wrist 3 (0, d6, 0) rpy
    (π/2, π, π); ``base_link``-``base_link_inertia`` and ``base_link``-``base`` rpy (0, 0, π),
    ``wrist_3_link``-``flange`` rpy (0, -π/2, -π/2), ``flange``-``tool0`` rpy (π/2, 0, π/2).
    """
    d, a = UR5E_DH['d'], UR5E_DH['a']
    pi, half = np.pi, np.pi / 2
    r = repr  # every number to its last digit: the URDF is exact
    sensor = setup.tool_to_sensor()
    sensor_rpy = _rpy_of(sensor[:3, :3])
    mx, my, mz = setup.mount_xyz

    def joint(name: str, kind: str, parent: str, child: str, xyz, rpy, axis: bool) -> str:
        lines = [
            f'  <joint name="{name}" type="{kind}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{" ".join(r(float(v)) for v in xyz)}" '
            f'rpy="{" ".join(r(float(v)) for v in rpy)}"/>',
        ]
        if axis:
            lines += [
                '    <axis xyz="0 0 1"/>',
                f'    <limit lower="{r(-2 * pi)}" upper="{r(2 * pi)}" effort="150" '
                'velocity="3.14"/>',
            ]
        lines.append('  </joint>')
        return '\n'.join(lines)

    links = ['world', 'base_link', 'base_link_inertia', *_LINKS, 'base', 'flange', 'tool0', SENSOR]
    origins = [
        ((0.0, 0.0, d[0]), (0.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0), (half, 0.0, 0.0)),
        ((a[1], 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((a[2], 0.0, d[3]), (0.0, 0.0, 0.0)),
        ((0.0, -d[4], 0.0), (half, 0.0, 0.0)),
        ((0.0, d[5], 0.0), (half, pi, pi)),
    ]
    parents = ['base_link_inertia', *_LINKS[:-1]]
    joints = [
        joint('world_joint', 'fixed', 'world', 'base_link', (mx, my, mz),
              (0.0, 0.0, setup.mount_yaw), False),
        joint('base_link-base_link_inertia', 'fixed', 'base_link', 'base_link_inertia',
              (0, 0, 0), (0.0, 0.0, pi), False),
        *[
            joint(name, 'revolute', parent, child, xyz, rpy, True)
            for name, parent, child, (xyz, rpy) in zip(
                JOINT_NAMES, parents, _LINKS, origins, strict=True
            )
        ],
        joint('base_link-base_fixed_joint', 'fixed', 'base_link', 'base', (0, 0, 0),
              (0.0, 0.0, pi), False),
        joint('wrist_3-flange', 'fixed', 'wrist_3_link', 'flange', (0, 0, 0),
              (0.0, -half, -half), False),
        joint('flange-tool0', 'fixed', 'flange', 'tool0', (0, 0, 0), (half, 0.0, half), False),
        joint('tool0-ft_sensor', 'fixed', 'tool0', SENSOR, sensor[:3, 3], sensor_rpy, False),
    ]  # fmt: skip
    body = '\n'.join([*(f'  <link name="{name}"/>' for name in links), *joints])
    return f'<?xml version="1.0"?>\n<robot name="ur5e_ft">\n{body}\n</robot>\n'


def dh_transforms(q: ArrayLike) -> NDArray[np.float64]:
    """``X_0_i`` (n, 7, 4, 4), i = 0..6, of the DH frames in the DH base at ``q`` (n, 6)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    n = q.shape[0]
    out = np.empty((n, 7, 4, 4))
    out[:, 0] = np.eye(4)
    for i in range(6):
        th, d, a, al = q[:, i], UR5E_DH['d'][i], UR5E_DH['a'][i], UR5E_DH['alpha'][i]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        A = np.zeros((n, 4, 4))  # A_i = Rz(θ) Tz(d) Tx(a) Rx(α)
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a * ct
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a * st
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, d
        A[:, 3, 3] = 1.0
        out[:, i + 1] = out[:, i] @ A
    return out


def sensor_motion(
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    qdd: NDArray[np.float64],
    setup: ArmSetup = ArmSetup(),
) -> MotionSamples:
    """Pose of S in W and its exact velocities and accelerations (module docstring's forward
    recursion), as the simulator's :class:`~fayet_ros.sim.motions.MotionSamples`."""
    X0 = setup.world_to_dh_base()
    X = X0 @ dh_transforms(q)  # X_W_i
    n = q.shape[0]
    w, al, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(6):
        z = X[:, i, :3, 2]  # axis of joint i+1 in W
        r = X[:, i + 1, :3, 3] - X[:, i, :3, 3]
        wz = qd[:, i, None] * z
        al = al + qdd[:, i, None] * z + np.cross(w, wz)
        w = w + wz
        acc = acc + np.cross(al, r) + np.cross(w, np.cross(w, r))
    X6S = setup.tool_to_sensor()
    R6 = X[:, 6, :3, :3]
    r = R6 @ X6S[:3, 3]
    acc = acc + np.cross(al, r) + np.cross(w, np.cross(w, r))
    R = R6 @ X6S[:3, :3]
    Rt = np.swapaxes(R, 1, 2)
    T = X[:, 6, :3, 3] + r
    return MotionSamples(t, R, T, acc, (Rt @ w[..., None])[..., 0], (Rt @ al[..., None])[..., 0])


@dataclass(frozen=True)
class FourierTrajectory:
    """Joint excitation ``q(t)`` (module docstring): ``q0`` (6,), coefficients ``a``, ``b``
    (6, L) [rad/s], base frequency ``f_base`` [Hz]."""

    q0: NDArray[np.float64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    f_base: float

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        *,
        amplitudes: ArrayLike = (0.6, 0.4, 0.5, 1.0, 1.0, 1.5),
        f_base: float = 0.1,
        harmonics: int = 5,
        q0: ArrayLike = (0.0, -1.7, 1.6, -1.5, -1.4, 0.0),
    ) -> FourierTrajectory:
        """Seeded coefficients, each joint scaled so that its largest excursion from ``q0``
        is ``amplitudes`` [rad]."""
        ell = np.arange(1, harmonics + 1)
        a = rng.uniform(-1.0, 1.0, (6, harmonics)) * ell  # more acceleration in the harmonics
        b = rng.uniform(-1.0, 1.0, (6, harmonics)) * ell
        traj = cls(np.asarray(q0, float), a, b, f_base)
        t = np.linspace(0.0, 1.0 / f_base, 2001)
        q, _, _ = traj.sample(t)
        swing = np.abs(q - traj.q0).max(axis=0)
        scale = np.asarray(amplitudes, float) / swing
        return cls(traj.q0, a * scale[:, None], b * scale[:, None], f_base)

    def sample(
        self, t: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``q``, ``qd``, ``qdd`` (n, 6) at times ``t`` (n,) [s]."""
        t = np.asarray(t, dtype=np.float64)
        lw = 2 * np.pi * self.f_base * np.arange(1, self.a.shape[1] + 1)  # l ω_f
        s, c = np.sin(t[:, None] * lw), np.cos(t[:, None] * lw)  # (n, L)
        q = self.q0 + s @ (self.a / lw).T - c @ (self.b / lw).T
        qd = c @ self.a.T + s @ self.b.T
        qdd = -s @ (self.a * lw).T + c @ (self.b * lw).T
        return q, qd, qdd


class JointMotion(Protocol):
    """A joint motion: ``sample(t) -> (q, qd, qdd)``, each (n, 6), at times ``t`` (n,) [s]."""

    def sample(
        self, t: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...


class SplineTrajectory:
    """Joint positions given at times (a trajectory file), interpolated by a cubic spline per
    joint with zero velocity at both ends (the motion starts and ends at rest); velocities
    and accelerations are the spline's derivatives. Before the first time and after the last
    the joints rest where they are."""

    def __init__(self, t: ArrayLike, positions: ArrayLike) -> None:
        from scipy.interpolate import CubicSpline  # the simulator's own dependency

        t = np.asarray(t, dtype=np.float64)
        q = np.asarray(positions, dtype=np.float64)
        if t.ndim != 1 or q.shape != (t.size, 6) or t.size < 4 or not np.all(np.diff(t) > 0):
            raise ValueError(
                f'Expected rising times (n,) and positions (n, 6), n >= 4, got {t.shape}, '
                f'{q.shape}.'
            )
        self.t0, self.t1 = float(t[0]), float(t[-1])
        self._spline = CubicSpline(t, q, axis=0, bc_type='clamped')

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    def sample(
        self, t: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        t = np.asarray(t, dtype=np.float64)
        inside = ((t >= self.t0) & (t <= self.t1))[:, None]
        tc = np.clip(t, self.t0, self.t1)
        q = self._spline(tc)
        qd = np.where(inside, self._spline(tc, 1), 0.0)
        qdd = np.where(inside, self._spline(tc, 2), 0.0)
        return q, qd, qdd


@dataclass(frozen=True)
class ArmNoise:
    """Measurement noise: joint positions σ [rad], wrench σ [N], [N m], and the resolution of
    the encoders [rad] and of the sensor's converter [N], [N m] (0 = exact floats)."""

    joint: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    joint_step: float = 0.0
    force_step: float = 0.0
    torque_step: float = 0.0


#: The noise of the bundled arm recording: joints 2e-5 rad, wrench 0.2 N / 0.01 N m, and the
#: resolutions of an encoder (2^-18 rad) and of an F/T converter (2^-5 N, 2^-9 N m; far below
#: the noise, and the recorded floats compress).
ARM_NOISY = ArmNoise(
    joint=2e-5,
    force=0.2,
    torque=0.01,
    joint_step=2.0**-18,
    force_step=2.0**-5,
    torque_step=2.0**-9,
)
#: An un-zeroed sensor (its bias in S axes), as in the bundled noisy arm recording.
ARM_SENSOR = Sensor(bias_force=(1.2, -0.7, 2.5), bias_torque=(0.05, -0.08, 0.03))


def arm_payload() -> InertialParameters:
    """A 1.8 kg gripper-like payload on the sensor, about the sensor's origin in S axes: a
    body (1.4 kg block, tilted and off the axis) on an adapter plate (0.4 kg cylinder)."""
    block = box(
        1.4,
        [0.09, 0.12, 0.07],
        center=[0.012, -0.008, 0.075],
        rotation=rotation_vector_to_matrix([0.15, -0.2, 0.35]),
    )
    return composite(block, cylinder(0.4, 0.045, 0.02, center=[0.0, 0.0, 0.01]))


@dataclass(frozen=True)
class ArmRecording:
    """What a robot stack records: ``joint_states`` (noisy, at ``joint_rate``), the sensor's
    wrench (stamps, forces, torques in S as the sensor reports them, ``wrench_frame`` = its
    header frame_id), the URDF, the truth (payload about S's origin in S axes; the sensor),
    and the exact pose of S in W at each joint-state stamp (``true_positions``,
    ``true_quaternions``) for tests."""

    joint_states: JointStates
    wrench_stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]
    wrench_frame: str
    urdf: str
    truth: InertialParameters
    sensor: Sensor
    true_positions: NDArray[np.float64]
    true_quaternions: NDArray[np.float64]


def _quantise(x: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    return step * np.round(x / step) if step > 0 else x


def arm_experiment(
    *,
    duration: float = 40.0,
    joint_rate: float = 500.0,
    wrench_rate: float = 1000.0,
    wrench_offset: float = 0.00037,
    gravity: ArrayLike = (0.0, 0.0, -9.81),
    noise: ArmNoise = ArmNoise(),
    sensor: Sensor | None = None,
    rng: np.random.Generator,
    setup: ArmSetup = ArmSetup(),
    body: InertialParameters | None = None,
    trajectory: JointMotion | None = None,
    contacts: Sequence[Contact] = (),
) -> ArmRecording:
    """The arm under a seeded Fourier excitation: joint states at ``joint_rate``, the wrench
    at ``wrench_rate`` (its sampling grid ``wrench_offset`` [s] after the joints') as
    ``sensor`` reports it (its header stamps ``sensor.stamp_offset`` [s] after its sampling
    times). ``trajectory``: the joints' motion (default: a seeded
    :class:`FourierTrajectory`; a :class:`SplineTrajectory` of a trajectory file).
    ``contacts`` (:class:`fayet_ros.sim.contacts.Contact`, in S axes, times from the first
    wrench sample) are added to the wrench on the payload before the sensor's sign and offset,
    as :func:`fayet_ros.sim.contacts.with_contacts` does."""
    for name, value in (('duration', duration), ('joint_rate', joint_rate),
                        ('wrench_rate', wrench_rate)):  # fmt: skip
        if not value > 0:
            raise ValueError(f'Expected {name} > 0, got {value}.')
    body = arm_payload() if body is None else body
    sensor = Sensor() if sensor is None else sensor
    traj: JointMotion = FourierTrajectory.random(rng) if trajectory is None else trajectory
    t_joint = np.arange(int(np.floor(duration * joint_rate)) + 1) / joint_rate
    n_w = int(np.floor((duration - wrench_offset) * wrench_rate)) + 1
    t_wrench = wrench_offset + np.arange(n_w) / wrench_rate

    q, qd, qdd = traj.sample(t_wrench)
    motion = sensor_motion(t_wrench, q, qd, qdd, setup)
    force, torque = inverse_dynamics(body, motion, gravity)  # on the payload, S axes
    if contacts:
        contact_force, contact_torque = contact_wrench_at(contacts, t_wrench - t_wrench[0])
        force, torque = force + contact_force, torque + contact_torque
    sign = -1.0 if sensor.reaction else 1.0
    bias_f, bias_m = sensor.bias_at(t_wrench)
    force = sign * force + bias_f
    torque = sign * torque + bias_m
    if noise.force > 0:
        force = force + rng.normal(0.0, noise.force, force.shape)
    if noise.torque > 0:
        torque = torque + rng.normal(0.0, noise.torque, torque.shape)
    force, torque = _quantise(force, noise.force_step), _quantise(torque, noise.torque_step)

    qj, _, _ = traj.sample(t_joint)
    X = setup.world_to_dh_base() @ dh_transforms(qj)[:, 6] @ setup.tool_to_sensor()
    true_positions, true_quaternions = X[:, :3, 3].copy(), matrix_to_quaternion(X[:, :3, :3])
    if noise.joint > 0:
        qj = qj + rng.normal(0.0, noise.joint, qj.shape)
    qj = _quantise(qj, noise.joint_step)

    def stamps(t: NDArray[np.float64]) -> NDArray[np.int64]:
        return STAMP_ORIGIN_NS + np.round(t * 1e9).astype(np.int64)

    return ArmRecording(
        joint_states=JointStates(stamps(t_joint), JOINT_NAMES, qj),
        wrench_stamps=stamps(t_wrench + sensor.stamp_offset),
        forces=force,
        torques=torque,
        wrench_frame=SENSOR,
        urdf=urdf_text(setup),
        truth=body,
        sensor=sensor,
        true_positions=true_positions,
        true_quaternions=true_quaternions,
    )


def tf_of_joint_states(
    model: RobotModel, states: JointStates
) -> tuple[dict[tuple[str, str], NDArray[np.float64]], dict[tuple[str, str], NDArray[np.float64]]]:
    """What robot_state_publisher makes of joint states: the transform of every moving joint
    at each stamp, ``{(parent, child): X (n, 4, 4)}``, and of every fixed joint once,
    ``{(parent, child): X (4, 4)}`` (mimic joints from their leaders)."""
    index = {name: i for i, name in enumerate(states.names)}
    dynamic, static = {}, {}
    for joint in model.joints.values():
        if joint.moving:
            leader, mult, off = joint.mimic if joint.mimic else (joint.name, 1.0, 0.0)
            q = mult * states.positions[:, index[leader]] + off
            dynamic[(joint.parent, joint.child)] = joint.transforms(q)
        elif joint.type == 'fixed':
            static[(joint.parent, joint.child)] = joint.origin
    return dynamic, static
