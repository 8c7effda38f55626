"""Prescribed motions of the body with exact derivatives, the simulator's input.

Symbols (SI units): ``R`` (n, 3, 3) body B to world W; ``T`` (n, 3) position of A (the origin
of B) in W; ``omega_b``, ``alpha_b`` (n, 3) angular velocity and acceleration in B axes
(``R^T R_d = omega_b×``, ``R^T R_dd = omega_b×^2 + alpha_b×``).

- :class:`SumOfSines`: a robot's excitation, position and Z-Y-X Euler angles sums of sines
- :class:`StopAndGo` (:func:`stop_and_go`): rests and straight moves with trapezoidal
  velocity profiles (abrupt changes of acceleration), as a point-to-point program
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.fayet import skew
from fayet_ros.core.rotations import rotation_vector_to_matrix

__all__ = ['SumOfSines', 'MotionSamples', 'StopAndGo', 'stop_and_go']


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
