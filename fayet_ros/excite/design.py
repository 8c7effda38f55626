"""The information of the identification along a motion, the accuracy it predicts, and the
motion that maximises it under the robot's limits (docs/method.md §8).

Symbols (SI units; W the base frame, z up, gravity in W; B the body frame = the sensor's
frame, its origin A; the unknowns those ``fayet_identify`` estimates by default):

- unknowns ``x`` (17,): ``vech(H)`` (10, :mod:`fayet_ros.core.layout`), the sensor offset
  ``(b_F, b_M)`` (6, in B axes), the wrench's clock offset ``d`` [s] (docs/method.md §3.15)
- per sample: ``Psi = [[ω×ω× + α×, u], [0, 0]]``, ``u = R^T (T̈ - gravity)`` (M9) and its
  time derivative ``dPsi = [[α×ω× + ω×α× + α̇×, u̇], [0, 0]]``, ``u̇ = R^T T⃛ - ω × u``
  (ω, α, α̇ in B axes, :mod:`fayet_ros.excite.motion`)
- regressor ``G`` (6, 17): the torque and force rows of the model wrench
  ``Psi Z - Z Psi^T + K`` (M11), (M33) for each unknown, and ``-dGamma`` for d, with
  ``dGamma = dPsi H0 - H0 dPsi^T`` the derivative of the true wrench at the payload guess H0
  (the model of the recorded wrench is ``Gamma - d dGamma`` to first order, (M52))
- white wrench noise of σ_F [N], σ_M [N m] per axis at ``rate`` f_w: its spectral density
  σ²/f_w; least squares on the filtered samples (the same filter on both sides, §5.3,
  its pass band above the motion's content) then has the information

      Info = f_w ∫ G^T diag(σ_M^-2 (3), σ_F^-2 (3)) G dt
           = f_w / σ_M² [[N_s, -b_d], [-b_d^T, 2 a_s]]

  with ``N_s``, ``b_d``, ``a_s`` the force-weighted (s = σ_M / σ_F, §3.7) normal matrix, lag
  vector and lag curvature of the estimator's own running sums (:class:`FayetSums` fed the
  noise-free model wrench): :func:`information` computes it that way, :class:`Regressor`
  the first way (the optimiser's, with its gradient); a test checks they agree
- predicted covariance ``C = Info^-1``; of (m, c, I_G) by the delta method at H0
  (:func:`fayet_ros.core.uncertainty.derived_jacobian`)
- criteria (minimised): ``inertia``: ``log E ||ΔI_G||_F^2 = log tr(J_I C J_I^T W_F)``
  (W_F weighs the off-diagonal entries twice); ``d-optimal``: ``-log det Info``
- the motion: :class:`~fayet_ros.excite.fourier.FourierMotion` at rest at both ends,
  ``θ`` its free coefficients (:class:`~fayet_ros.excite.fourier.RestToRest`); limits at
  every instant: each joint's position within ``[lower, upper]``, ``|qd| <= V``,
  ``|qdd| <= A``, B's origin above ``min_height`` (z in W); in the optimiser as smooth
  maxima over a grid of ``check_rate``, ``smax(f) = max f + log Σ exp(β (f - max f)) / β``
  (never below the grid's maximum); the result is then checked densely
  (:func:`check_limits`)

Numpy and scipy (``scipy.optimize``); no ROS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import time
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.core.layout import WITH_BIAS
from fayet_ros.core.sums import FayetSums, rhs_of
from fayet_ros.core.uncertainty import derived_jacobian, weighted_normal_equations
from fayet_ros.excite.fourier import FourierMotion, RestToRest, basis
from fayet_ros.excite.motion import BodyMotion, body_motion, position_jacobian
from fayet_ros.robot.model import Chain

__all__ = [
    'GRAVITY',
    'CRITERIA',
    'DesignError',
    'Limits',
    'WrenchNoise',
    'Prediction',
    'DesignSettings',
    'Design',
    'LimitCheck',
    'Sampled',
    'payload_guess',
    'psi_of',
    'Regressor',
    'information',
    'predict',
    'design_motion',
    'check_limits',
    'reach',
    'example_motion',
    'prediction_of',
]

GRAVITY = (0.0, 0.0, -9.81)
CRITERIA = ('inertia', 'd-optimal')
#: Unknowns: 16 of the layout with the offset, then the clock offset
N_UNKNOWNS = WITH_BIAS.n + 1
# Frobenius weights of the upper triangle of I_G (xx, xy, xz, yy, yz, zz)
_FROBENIUS = np.array([1.0, 2.0, 2.0, 1.0, 2.0, 1.0])
# The smooth maximum's sharpness, per unit of the limit: it overestimates the maximum by
# log(samples near the peak) / 60 of the limit, which the polish gives back; sharper ones
# (300) stall SLSQP, softer ones (15, 30) design worse motions (measured on the bundled arm)
_SHARPNESS = 60.0


#: Samples of a motion: q, qd, qdd, qddd (n, k each)
Sequence4 = tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]


class DesignError(Exception):
    """A motion that cannot be designed as asked (limits that leave no room, a start outside
    them)."""


@dataclass(frozen=True)
class Limits:
    """Per joint of the chain (k,): position bounds ``lower``, ``upper``, speed ``velocity``,
    ``acceleration``; ``min_height``: B's origin above W's z = 0 [m] (None: no bound)."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    min_height: float | None = None

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, k), dtype=np.float64) for k in
                  ('lower', 'upper', 'velocity', 'acceleration')]  # fmt: skip
        k = arrays[0].shape
        if any(a.shape != k or a.ndim != 1 for a in arrays):
            raise DesignError(
                f'expected limits of one shape (k,), got {[a.shape for a in arrays]}'
            )
        if np.any(arrays[0] > arrays[1]):
            raise DesignError('expected lower <= upper for every joint')
        if np.any(~(arrays[2] > 0)) or np.any(~(arrays[3] > 0)):
            raise DesignError('expected velocity and acceleration limits > 0 for every joint')
        for name, a in zip(('lower', 'upper', 'velocity', 'acceleration'), arrays, strict=True):
            object.__setattr__(self, name, a)


@dataclass(frozen=True)
class WrenchNoise:
    """White noise of the wrench per axis: ``force`` σ [N], ``torque`` σ [N m], sampled at
    ``rate`` [Hz]."""

    force: float = 0.2
    torque: float = 0.01
    rate: float = 1000.0

    def __post_init__(self) -> None:
        if not (self.force > 0 and self.torque > 0 and self.rate > 0):
            raise DesignError(
                f'expected noise > 0 and a rate > 0, got {self.force} N, {self.torque} N m, '
                f'{self.rate} Hz'
            )

    @property
    def weights(self) -> NDArray[np.float64]:
        """``f_w diag(σ_M^-2 (3), σ_F^-2 (3))`` of the regressor's rows (torque, force)."""
        return self.rate * np.array([self.torque**-2] * 3 + [self.force**-2] * 3)


def payload_guess(mass: float, com: ArrayLike) -> InertialParameters:
    """A guess of the payload from its mass and COM: a uniform cube of 0.1 m at the COM."""
    if not mass > 0:
        raise DesignError(f'expected a payload mass > 0, got {mass}')
    return box(float(mass), [0.1, 0.1, 0.1], center=np.asarray(com, dtype=np.float64))


def _hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``v×`` (n, 3, 3) of rows (n, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def psi_of(
    m: BodyMotion, gravity: ArrayLike = GRAVITY
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """``Psi`` and (with the jerks in ``m``) ``dPsi`` (n, 4, 4) of the module docstring."""
    g = np.asarray(gravity, dtype=np.float64)
    n = m.T.shape[0]
    W, Al = _hat(m.omega), _hat(m.alpha)
    Psi = np.zeros((n, 4, 4))
    Psi[:, :3, :3] = W @ W + Al  # R^T R̈
    u = np.einsum('nji,nj->ni', m.R, m.acceleration - g)  # R^T (T̈ - gravity)
    Psi[:, :3, 3] = u
    if m.jerk is None or m.alpha_dot is None:
        return Psi, None
    dPsi = np.zeros((n, 4, 4))
    dPsi[:, :3, :3] = Al @ W + W @ Al + _hat(m.alpha_dot)
    dPsi[:, :3, 3] = np.einsum('nji,nj->ni', m.R, m.jerk) - np.cross(m.omega, u)
    return Psi, dPsi


def _psi_to_rows() -> NDArray[np.float64]:
    """``T`` (16, 60): ``vec(Psi) T`` = the torque and force rows (6) of ``Psi E_a - E_a
    Psi^T`` for the ten symmetric basis matrices E_a (a = 0..9), row-major (6, 10)."""
    E = WITH_BIAS.basis[:10]
    out = np.zeros((16, 6, 10))
    for idx in range(16):
        P = np.zeros((4, 4))
        P.flat[idx] = 1.0
        A = P @ E - E @ P.T  # (10, 4, 4)
        out[idx, 0], out[idx, 1], out[idx, 2] = A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]
        out[idx, 3:] = A[:, :3, 3].T
    return out.reshape(16, 60)


_ROWS = _psi_to_rows()


class Regressor:
    """The regressor G (n, 6, 17) of the module docstring along a chain, for a payload guess
    ``body``."""

    def __init__(
        self, chain: Chain, body: InertialParameters, gravity: ArrayLike = GRAVITY
    ) -> None:
        self.chain = chain
        self.body = body
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.h0 = WITH_BIAS.pack(body.pseudo_inertia)[:10]

    def of_psi(self, Psi: NDArray[np.float64], dPsi: NDArray[np.float64]) -> NDArray[np.float64]:
        n = Psi.shape[0]
        G = np.zeros((n, 6, N_UNKNOWNS))
        G[:, :, :10] = (Psi.reshape(n, 16) @ _ROWS).reshape(n, 6, 10)
        G[:, 3:6, 10:13] = np.eye(3)  # b_F
        G[:, 0:3, 13:16] = np.eye(3)  # b_M
        G[:, :, 16] = -((dPsi.reshape(n, 16) @ _ROWS).reshape(n, 6, 10) @ self.h0)
        return G

    def __call__(
        self,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        qdd: NDArray[np.float64],
        qddd: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        Psi, dPsi = psi_of(body_motion(self.chain, q, qd, qdd, qddd), self.gravity)
        assert dPsi is not None  # the jerks were given
        return self.of_psi(Psi, dPsi)


def information(
    chain: Chain,
    samples: Sequence4,
    weights: NDArray[np.float64],
    body: InertialParameters,
    noise: WrenchNoise,
    gravity: ArrayLike = GRAVITY,
) -> NDArray[np.float64]:
    """``Info`` (17, 17) of the module docstring from the estimator's running sums: the
    samples ``(q, qd, qdd, qddd)`` (n, k each) with integration ``weights`` (n,) [s], the
    model wrench of ``body`` (its offset zero) in place of the measured one."""
    Psi, dPsi = psi_of(body_motion(chain, *samples), gravity)
    assert dPsi is not None
    H0 = body.pseudo_inertia
    sums = FayetSums()
    Gamma = Psi @ H0 - H0 @ np.swapaxes(Psi, 1, 2)  # the model wrench, (M11)
    dGamma = dPsi @ H0 - H0 @ np.swapaxes(dPsi, 1, 2)
    sums.add(Psi, Gamma, weights, dGamma)
    s = noise.torque / noise.force  # the force weight of least variance (M25)
    N = weighted_normal_equations(sums, s, WITH_BIAS)[0]
    b_d = rhs_of(sums.Xd[None], sums.Gd[None], WITH_BIAS, s)[0]
    a_s = sums.a_torque + s * s * sums.a_force
    info = np.zeros((N_UNKNOWNS, N_UNKNOWNS))
    info[:16, :16], info[:16, 16], info[16, :16], info[16, 16] = N, -b_d, -b_d, 2 * a_s
    return noise.rate / noise.torque**2 * info


@dataclass(frozen=True)
class Prediction:
    """Predicted standard deviations: ``mass`` [kg], ``com`` (3,) [m], ``inertia`` (3, 3)
    [kg m²] of each entry of I_G, ``bias_force`` (3,) [N], ``bias_torque`` (3,) [N m],
    ``time_offset`` [s]; ``com_rms`` = sqrt E|Δc|², ``inertia_rms`` = sqrt E||ΔI_G||_F²,
    ``inertia_relative`` = ``inertia_rms`` / ||I_G||_F of the guess. Infinite where the
    motion leaves a direction unexcited."""

    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]
    bias_force: NDArray[np.float64]
    bias_torque: NDArray[np.float64]
    time_offset: float
    com_rms: float
    inertia_rms: float
    inertia_relative: float


def _covariance(info: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Info^-1 by a Cholesky factor of the unit-diagonal Info; None when it is singular."""
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    S = info / np.outer(d, d)
    w = np.linalg.eigvalsh(S)
    if not w[0] > 1e-12 * w[-1]:
        return None
    return np.linalg.inv(S) / np.outer(d, d)


def predict(info: NDArray[np.float64], body: InertialParameters) -> Prediction:
    """The standard deviations (:class:`Prediction`) of the information ``info`` (17, 17) at
    the payload guess ``body``."""
    C = _covariance(info)
    if C is None:
        inf3 = np.full(3, np.inf)
        return Prediction(np.inf, inf3, np.full((3, 3), np.inf), inf3, inf3, np.inf,
                          np.inf, np.inf, np.inf)  # fmt: skip
    x0 = np.concatenate([WITH_BIAS.pack(body.pseudo_inertia), [0.0]])
    J = derived_jacobian(x0)  # (10, 17)
    D = J @ C @ J.T
    var = np.maximum(np.diag(D), 0.0)
    std_I = np.zeros((3, 3))
    std_I[np.triu_indices(3)] = np.sqrt(var[4:])
    std_I = std_I + np.triu(std_I, 1).T
    inertia_rms = float(np.sqrt(_FROBENIUS @ var[4:]))
    bias = np.sqrt(np.maximum(np.diag(C)[10:16], 0.0))
    return Prediction(
        mass=float(np.sqrt(var[0])),
        com=np.sqrt(var[1:4]),
        inertia=std_I,
        bias_force=bias[:3],
        bias_torque=bias[3:],
        time_offset=float(np.sqrt(max(C[16, 16], 0.0))),
        com_rms=float(np.sqrt(var[1:4].sum())),
        inertia_rms=inertia_rms,
        inertia_relative=inertia_rms / float(np.linalg.norm(body.inertia)),
    )


# ------------------------------------------------------------------------------- criteria
def _criterion(
    name: str, body: InertialParameters
) -> Callable[[NDArray[np.float64]], tuple[float, NDArray[np.float64]]]:
    """``f(Info) -> (value, df/dInfo)`` of a criterion (module docstring)."""
    if name not in CRITERIA:
        raise DesignError(f'expected a criterion in {", ".join(CRITERIA)}, got {name!r}')
    x0 = np.concatenate([WITH_BIAS.pack(body.pseudo_inertia), [0.0]])
    J_I = derived_jacobian(x0)[4:]  # (6, 17): the upper triangle of I_G
    Wj = J_I.T @ (_FROBENIUS[:, None] * J_I)  # (17, 17)

    def inertia(info: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        C = _covariance(info)
        if C is None:
            return np.inf, np.zeros_like(info)
        t = float(np.sum(Wj * C))  # tr(Wj C)
        # d log tr(Wj Info^-1) = -Info^-1 Wj Info^-1 / tr
        return float(np.log(t)), -(C @ Wj @ C) / t

    def d_optimal(info: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        C = _covariance(info)
        if C is None:
            return np.inf, np.zeros_like(info)
        sign, logdet = np.linalg.slogdet(info)
        return -float(logdet), -C

    return inertia if name == 'inertia' else d_optimal


# ------------------------------------------------------------------------------- limits
def reach(chain: Chain) -> NDArray[np.float64]:
    """``ρ_j`` (k,): a bound on the distance from each actuated joint's axis to B's origin at
    any configuration (the lengths of the joint origins between them, and the strokes of
    the prismatic joints between them), taken over the moving joints that follow each."""

    def stroke(joint: object) -> float:
        lim = getattr(joint, 'limit', None)
        if lim is None or lim.lower is None or lim.upper is None:
            return 0.0
        return max(abs(lim.lower), abs(lim.upper))

    # the path from W to B as (joint, its origin's length) in the order met from W
    path = [*reversed(chain.up), *chain.down]
    lengths = []
    for i, joint in enumerate(path):
        part_up = i < len(chain.up)
        length = float(np.linalg.norm(joint.origin[:3, 3]))
        lengths.append((joint, length, part_up))
    column = {name: i for i, name in enumerate(chain.actuated)}
    rho = np.zeros(len(chain.actuated))
    for i, (joint, _, part_up) in enumerate(lengths):
        if not joint.moving:
            continue
        # from joint i's frame to B: its own origin when crossed from the child side, then
        # every joint after it on the path
        after = lengths[i:] if part_up else lengths[i + 1 :]
        r = sum(length for _, length, _ in after)
        r += sum(stroke(j) for j, _, _ in lengths[i + 1 :] if j.type == 'prismatic')
        col = column[joint.mimic[0] if joint.mimic else joint.name]
        rho[col] = max(rho[col], r)
    return rho


def _lowest(chain: Chain, q: NDArray[np.float64], limits: Limits, h: float) -> tuple[float, float]:
    """The lowest height of B's origin that samples ``q`` (n, k), ``h`` s apart, allow at
    any instant between them, and the margin taken off the lowest sample for that."""
    z = chain.transforms(q)[:, 2, 3]
    pad = h / 2 * float(reach(chain) @ limits.velocity)  # |ż| <= Σ ρ_j V_j
    return float(z.min()) - pad, pad


class Sampled(Protocol):
    """A joint motion: ``duration`` [s] and ``sample(t, order) -> [q, qd, ...]``."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: ArrayLike, order: int = 2) -> list[NDArray[np.float64]]: ...


@dataclass(frozen=True)
class LimitCheck:
    """What a dense check of a motion found: per joint (k,) the largest ``position`` above
    ``lower`` and ``upper`` as (min, max) of q, peak ``velocity`` and ``acceleration``; the
    lowest ``height`` of B's origin; the ``margins`` added between samples (velocity,
    acceleration, position (k,), height); ``violations``: one line per limit broken (empty:
    every limit holds at every instant)."""

    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    height: float
    margins: dict[str, NDArray[np.float64] | float]
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations


def check_limits(
    chain: Chain,
    motion: Sampled,
    limits: Limits,
    *,
    rate: float = 1000.0,
    derivative_bounds: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    names: tuple[str, ...] | None = None,
) -> LimitCheck:
    """Check ``motion`` against ``limits`` at every instant: sampled at ``rate``, plus what
    a function can do between samples h apart — at most ``h²/8 max|f''|`` above the larger of
    its two samples (the error of linear interpolation) for q, qd and qdd, with
    ``derivative_bounds`` = bounds (k,) of the jerk and the snap over the whole motion (the
    acceleration limit bounds q''; None: from the samples' own differences, times 2), and
    ``h/2 · Σ_j ρ_j V_j`` (the speed bound of B's origin, :func:`reach`) below the lowest
    sampled height."""
    names = names or chain.actuated
    n = int(np.ceil(motion.duration * rate)) + 1
    t = np.linspace(0.0, motion.duration, n)
    h = t[1] - t[0] if n > 1 else 0.0
    q, qd, qdd = motion.sample(t, 2)
    if derivative_bounds is None:
        jerk = 2 * np.abs(np.diff(qdd, axis=0)).max(axis=0) / max(h, 1e-12)
        snap = 2 * np.abs(np.diff(qdd, 2, axis=0)).max(axis=0) / max(h * h, 1e-24)
    else:
        jerk, snap = derivative_bounds
    pad_q = h * h / 8 * limits.acceleration
    pad_v = h * h / 8 * jerk
    pad_a = h * h / 8 * snap
    q_min, q_max = q.min(axis=0) - pad_q, q.max(axis=0) + pad_q
    v_peak = np.abs(qd).max(axis=0) + pad_v
    a_peak = np.abs(qdd).max(axis=0) + pad_a
    lowest, pad_z = _lowest(chain, q, limits, h)
    bad = []
    for i, name in enumerate(names):
        if q_min[i] < limits.lower[i]:
            bad.append(f'{name}: position {q_min[i]:.4f} below {limits.lower[i]:.4f} rad')
        if q_max[i] > limits.upper[i]:
            bad.append(f'{name}: position {q_max[i]:.4f} above {limits.upper[i]:.4f} rad')
        if v_peak[i] > limits.velocity[i]:
            bad.append(f'{name}: speed {v_peak[i]:.4f} above {limits.velocity[i]:.4f} rad/s')
        if a_peak[i] > limits.acceleration[i]:
            bad.append(
                f'{name}: acceleration {a_peak[i]:.4f} above {limits.acceleration[i]:.4f} rad/s^2'
            )
    if limits.min_height is not None and lowest < limits.min_height:
        bad.append(f'{chain.tip}: {lowest:.4f} m above {chain.base}, below {limits.min_height} m')
    for end, row in (('start', 0), ('end', -1)):
        if np.abs(qd[row]).max() > 1e-9 or np.abs(qdd[row]).max() > 1e-9:
            bad.append(f'not at rest at the {end}')
    return LimitCheck(q_min, q_max, v_peak, a_peak, lowest,
                      {'position': pad_q, 'velocity': pad_v, 'acceleration': pad_a,
                       'height': pad_z}, bad)  # fmt: skip


# ------------------------------------------------------------------------------- design
@dataclass(frozen=True)
class DesignSettings:
    """``duration`` [s]; the harmonics of 1/duration from ``min_frequency`` to
    ``max_frequency`` [Hz] (below the pipeline's 4 Hz low-pass, which then passes the motion
    whole); the information on a grid of ``information_rate`` [Hz] (the trapezoid rule of a
    periodic integrand), the limits on one of ``check_rate``; ``criterion`` (``CRITERIA``);
    SLSQP's ``iterations``; ``seed`` and number of ``tries`` of the first guess."""

    duration: float = 30.0
    min_frequency: float = 0.1
    max_frequency: float = 0.6
    information_rate: float = 3.0
    check_rate: float = 20.0
    criterion: str = 'inertia'
    iterations: int = 200
    seed: int = 1
    tries: int = 8

    @property
    def harmonics(self) -> NDArray[np.float64]:
        """The harmonic numbers l of 1/duration between the two frequencies (at least 2)."""
        lo = max(1, int(np.ceil(self.min_frequency * self.duration - 1e-9)))
        hi = max(lo + 1, int(np.floor(self.max_frequency * self.duration + 1e-9)))
        return np.arange(lo, hi + 1, dtype=np.float64)


@dataclass(frozen=True)
class Design:
    """A designed motion, its prediction, its dense check, and how the design went
    (``seconds`` of wall time, SLSQP's ``iterations`` and ``message``, the criterion's
    value at the first guess and at the end)."""

    motion: FourierMotion
    prediction: Prediction
    check: LimitCheck
    seconds: float
    iterations: int
    message: str
    first: float
    value: float


def _smax(F: NDArray[np.float64], beta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Smooth maxima (k,) of the columns of F (n, k) and their weights (n, k) (gradients)."""
    top = F.max(axis=0)
    e = np.exp(beta * (F - top))
    s = e.sum(axis=0)
    return top + np.log(s) / beta, e / s


class _Problem:
    """The optimisation (module docstring): variables ``z`` (k (2L - 2),), ``θ = V z``."""

    def __init__(
        self,
        chain: Chain,
        start: NDArray[np.float64],
        limits: Limits,
        settings: DesignSettings,
        noise: WrenchNoise,
        body: InertialParameters,
        gravity: NDArray[np.float64],
    ) -> None:
        self.chain, self.start, self.limits = chain, start, limits
        self.k = start.shape[0]
        self.rest = RestToRest(settings.harmonics)
        self.duration = settings.duration
        ells = settings.harmonics
        self.omega = 2 * np.pi / self.duration * ells
        m = max(int(np.ceil(settings.information_rate * self.duration)), int(5 * ells[-1]) + 1)
        t = np.arange(m) * (self.duration / m)  # periodic: the trapezoid rule is exact
        self.w = np.full(m, self.duration / m)
        # y^(d) = Φ^(d) M θ for d = 0..3: (4, m, 2L - 2)
        self.Phi = np.stack([basis(t, self.omega, d) @ self.rest.M for d in range(4)])
        mc = int(np.ceil(settings.check_rate * self.duration))
        tc = np.arange(mc + 1) * (self.duration / mc)
        self.Phic = np.stack([basis(tc, self.omega, d) @ self.rest.M for d in range(3)])
        self.regressor = Regressor(chain, body, gravity)
        self.rows = noise.weights
        self.criterion = _criterion(settings.criterion, body)
        self.scale = limits.velocity  # θ_i = V_i z_i
        self.up = limits.upper - start
        self.down = start - limits.lower
        self.evaluations = 0
        self._cached: tuple[bytes, tuple[NDArray, NDArray]] | None = None

    def theta(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return z.reshape(self.k, -1) * self.scale[:, None]

    def motion(self, z: NDArray[np.float64]) -> FourierMotion:
        return self.rest.motion(self.start, self.theta(z), self.duration)

    def objective(
        self, z: NDArray[np.float64], gradient: bool = True
    ) -> tuple[float, NDArray[np.float64]]:
        """The criterion and its gradient in z: through the samples ``y`` (q, qd, qdd,
        qddd), each sample's share of Info by forward differences of its regressor."""
        self.evaluations += 1
        th = self.theta(z)  # (k, P)
        y = np.einsum('dmp,kp->dmk', self.Phi, th)
        y[0] += self.start
        m, k = y.shape[1], self.k
        if not gradient:
            G = self.regressor(y[0], y[1], y[2], y[3])
            info = np.einsum('m,mra,r,mrb->ab', self.w, G, self.rows, G)
            return self.criterion(info)[0], np.zeros_like(z)
        steps = np.array([1e-6, 1e-6, 1e-5, 1e-4])  # q, qd, qdd, qddd
        # the base samples, then each of the 4 k inputs moved by its step
        batch = np.repeat(y[:, None], 1 + 4 * k, axis=1)  # (4, 1 + 4k, m, k)
        for d in range(4):
            for j in range(k):
                batch[d, 1 + d * k + j, :, j] += steps[d]
        flat = batch.reshape(4, -1, k)
        Psi, dPsi = psi_of(body_motion(self.chain, *flat), self.regressor.gravity)
        assert dPsi is not None
        Psi, dPsi = Psi.reshape(1 + 4 * k, m, 16), dPsi.reshape(1 + 4 * k, m, 16)
        G = self.regressor.of_psi(Psi[0].reshape(m, 4, 4), dPsi[0].reshape(m, 4, 4))
        info = np.einsum('m,mra,r,mrb->ab', self.w, G, self.rows, G)
        value, D = self.criterion(info)
        if not np.isfinite(value):
            return 1e10, np.zeros_like(z)
        # d value / d y_(d, j, m) = 2 w_m <rows G_m D, dG_m>, and G is linear in (Psi, dPsi):
        # <E, G> = vec(Psi) . (ROWS vec E[:, :10]) - vec(dPsi) . (ROWS vec(E[:, 16] h0^T))
        E = (self.rows[None, :, None] * G) @ D  # (m, 6, 17)
        e_psi = E[:, :, :10].reshape(m, 60) @ _ROWS.T  # (m, 16)
        e_dpsi = -(E[:, :, 16:17] * self.regressor.h0[None, None, :]).reshape(m, 60) @ _ROWS.T
        share = np.einsum('imp,mp->im', Psi, e_psi) + np.einsum('imp,mp->im', dPsi, e_dpsi)
        dy = 2 * self.w[None, :] * (share[1:] - share[0]) / np.repeat(steps, k)[:, None]
        grad = np.einsum('dmp,dkm->kp', self.Phi, dy.reshape(4, k, m))  # (k, P)
        return value, (grad * self.scale[:, None]).ravel()

    def constraints(self, z: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """Values (>= 0 when held) and their Jacobian of the limits on the check grid (the
        last z's kept: SLSQP asks for both apart)."""
        key = z.tobytes()
        if self._cached is None or self._cached[0] != key:
            self._cached = (key, self._constraints(z))
        return self._cached[1]

    def _constraints(self, z: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        th = self.theta(z)
        y = np.einsum('dmp,kp->dmk', self.Phic, th)  # q - start, qd, qdd
        k, P = th.shape
        values, grads = [], []

        def add(F: NDArray, wrt: NDArray, per: NDArray) -> None:
            # 1 - smax(F_i) for each joint i, F_i = ±y_i / limit_i; its gradient in θ_i is
            # -Σ_m weight_m dF_im/dθ_i = -(weights^T Φ) / limit_i (signs folded into Φ)
            s, wts = _smax(F, _SHARPNESS)
            g = -(wts.T @ wrt) * (self.scale / per)[:, None]  # (k, P)
            block = np.zeros((k, k, P))
            block[np.arange(k), np.arange(k)] = g
            values.append(1.0 - s)
            grads.append(block.reshape(k, k * P))

        up = np.maximum(self.up, 1e-9)
        down = np.maximum(self.down, 1e-9)
        Phi0 = self.Phic[0]
        add(y[0] / up, Phi0, up)
        add(-y[0] / down, -Phi0, down)
        for d, lim in ((1, self.limits.velocity), (2, self.limits.acceleration)):
            both = np.concatenate([self.Phic[d], -self.Phic[d]])
            add(np.concatenate([y[d], -y[d]]) / lim, both, lim)
        if self.limits.min_height is not None:
            T, dT = position_jacobian(self.chain, y[0] + self.start)
            # (h_min - z) / 0.1 m <= 0 at every instant: 1 - smax(1 + (h_min - z) / 0.1)
            F = (1.0 + (self.limits.min_height - T[:, 2]) / 0.1)[:, None]
            s, wts = _smax(F, _SHARPNESS)
            dz = dT[:, 2, :]  # dz/dq (m, k)
            g = np.einsum('m,mk,mp->kp', wts[:, 0], dz / 0.1, Phi0) * self.scale[:, None]
            values.append(1.0 - s)
            grads.append(g.reshape(1, k * P))
        return np.concatenate(values), np.concatenate(grads)


def _filled(problem: _Problem, theta: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """``θ`` with each joint scaled so that its tightest limit on the check grid is just met,
    then all joints shrunk together until the height holds; z, or None if it never does."""
    y = np.einsum('dmp,kp->dmk', problem.Phic, theta)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.max(np.stack([
            y[0].max(axis=0) / np.maximum(problem.up, 1e-12),
            -y[0].min(axis=0) / np.maximum(problem.down, 1e-12),
            np.abs(y[1]).max(axis=0) / problem.limits.velocity,
            np.abs(y[2]).max(axis=0) / problem.limits.acceleration,
        ]), axis=0)  # fmt: skip
    ratio = np.where(ratio > 0, ratio, 1.0) / 0.97  # a little inside the smooth maxima
    z = (theta / ratio[:, None] / problem.scale[:, None]).ravel()
    for _ in range(60):
        if problem.constraints(z)[0].min() >= 0:
            return z
        z = 0.95 * z
    return None


def _first_guess(problem: _Problem, seed: int, tries: int) -> NDArray[np.float64]:
    """The best of ``tries`` seeded guesses: coefficients of equal size in every harmonic,
    each joint scaled into its limits (:func:`_filled`)."""
    rng = np.random.default_rng(seed)
    best: tuple[float, NDArray[np.float64]] | None = None
    for _ in range(tries):
        coef = rng.uniform(-1.0, 1.0, (problem.k, 2 * problem.rest.harmonics))
        z = _filled(problem, coef @ problem.rest.M)
        if z is None:
            continue
        value = problem.objective(z, gradient=False)[0]
        if best is None or value < best[0]:
            best = (value, z)
    if best is None:
        raise DesignError('no motion near the start keeps B above --min-height')
    return best[1]


def _polish(
    chain: Chain, motion: FourierMotion, limits: Limits, rate: float
) -> tuple[FourierMotion, LimitCheck]:
    """Scale each joint's excursion so that its tightest limit is just met (the smooth
    maxima left some room), then, if B dips below the minimum height, all joints together
    by the largest factor that keeps it above (bisection; the start itself is above);
    return the motion and its dense check."""

    def checked(m: FourierMotion) -> LimitCheck:
        b = m.bounds()
        return check_limits(chain, m, limits, rate=rate, derivative_bounds=(b.jerk, b.snap))

    c = checked(motion)
    start = motion.start
    with np.errstate(divide='ignore', invalid='ignore'):
        ratios = np.stack([
            np.where(c.q_max - start > 0, (limits.upper - start) / (c.q_max - start), np.inf),
            np.where(start - c.q_min > 0, (start - limits.lower) / (start - c.q_min), np.inf),
            limits.velocity / c.velocity,
            limits.acceleration / c.acceleration,
        ])  # fmt: skip
    factors = np.min(ratios, axis=0) * (1.0 - 1e-5)
    factors = np.where(np.isfinite(factors), factors, 1.0)
    m = motion.scaled(factors)
    c = checked(m)
    if c.ok or limits.min_height is None:
        return m, c
    n = int(np.ceil(motion.duration * rate)) + 1
    t = np.linspace(0.0, motion.duration, n)
    dq = m.sample(t, 0)[0] - start
    lo, hi = 0.0, 1.0  # lo: a factor that holds the height
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if _lowest(chain, start + mid * dq, limits, t[1] - t[0])[0] >= limits.min_height:
            lo = mid
        else:
            hi = mid
    m = m.scaled(np.full(start.size, lo))
    return m, checked(m)


def design_motion(
    chain: Chain,
    start: ArrayLike,
    limits: Limits,
    *,
    settings: DesignSettings = DesignSettings(),
    noise: WrenchNoise = WrenchNoise(),
    body: InertialParameters | None = None,
    gravity: ArrayLike = GRAVITY,
    check_rate: float = 1000.0,
) -> Design:
    """The motion of ``settings.duration`` seconds from ``start`` (k,) back to it, at rest at
    both ends, that minimises the criterion (module docstring) for the payload guess ``body``
    (default: 1 kg at B's origin) under ``limits``, checked at ``check_rate``."""
    from scipy.optimize import minimize  # 0.3 s of imports: only when a motion is designed

    t0 = time.perf_counter()
    start = np.asarray(start, dtype=np.float64)
    k = len(chain.actuated)
    if start.shape != (k,):
        raise DesignError(
            f'expected {k} start positions ({", ".join(chain.actuated)}), got {start.size}'
        )
    if limits.lower.shape != (k,):
        raise DesignError(f'expected limits for {k} joints, got {limits.lower.shape[0]}')
    outside = [n for n, s, lo, hi in zip(chain.actuated, start, limits.lower, limits.upper,
                                        strict=True) if not lo <= s <= hi]  # fmt: skip
    if outside:
        raise DesignError(f'the start is outside the position limits of {", ".join(outside)}')
    body = payload_guess(1.0, (0.0, 0.0, 0.0)) if body is None else body
    g = np.asarray(gravity, dtype=np.float64)
    if limits.min_height is not None:
        z0 = chain.transforms(start[None])[0, 2, 3]
        if z0 < limits.min_height:
            raise DesignError(
                f'at the start {chain.tip} is {z0:.3f} m above {chain.base}, below '
                f'--min-height {limits.min_height} m'
            )
    problem = _Problem(chain, start, limits, settings, noise, body, g)
    z0 = _first_guess(problem, settings.seed, settings.tries)
    first = problem.objective(z0)[0]
    res = minimize(
        problem.objective,
        z0,
        jac=True,
        method='SLSQP',
        constraints=[
            {
                'type': 'ineq',
                'fun': lambda z: problem.constraints(z)[0],
                'jac': lambda z: problem.constraints(z)[1],
            }
        ],  # fmt: skip
        options={'maxiter': settings.iterations, 'ftol': 1e-7},
    )
    # the polish scales an iterate that SLSQP left outside the limits back into them
    motion, check = _polish(chain, problem.motion(res.x), limits, check_rate)
    pred_samples = _samples(motion, settings.duration, max(settings.information_rate, 50.0))
    info = information(chain, pred_samples[0], pred_samples[1], body, noise, g)
    crit = _criterion(settings.criterion, body)(info)[0]
    return Design(
        motion=motion,
        prediction=predict(info, body),
        check=check,
        seconds=time.perf_counter() - t0,
        iterations=int(res.nit),
        message=str(res.message),
        first=float(first),
        value=float(crit),
    )


def _samples(motion: Sampled, duration: float, rate: float) -> tuple[Sequence4, NDArray]:
    """``(q, qd, qdd, qddd)`` on a uniform grid over ``[0, duration]`` at ``rate`` and the
    trapezoid weights [s]."""
    n = int(np.ceil(duration * rate)) + 1
    t = np.linspace(0.0, duration, n)
    w = np.full(n, t[1] - t[0])
    w[0] = w[-1] = 0.5 * (t[1] - t[0])
    q, qd, qdd, qddd = motion.sample(t, 3)
    return (q, qd, qdd, qddd), w


def example_motion(start: ArrayLike, limits: Limits, *, seed: int = 1) -> FourierMotion:
    """The README's hand-written example motion for this chain, for comparison: Swevers'
    series of 5 harmonics of 0.1 Hz with seeded coefficients (``a_il, b_il`` uniform in
    ±l, as :meth:`fayet_ros.sim.arm.FourierTrajectory.random` draws them for the bundled
    arm recording), centred at ``start`` and each joint scaled into ``limits`` (positions,
    speeds, accelerations, sampled at 1 kHz over its 10 s period); periodic, not at rest at
    the ends, its height not bounded."""
    start = np.asarray(start, dtype=np.float64)
    k = start.size
    rng = np.random.default_rng(seed)
    ell = np.arange(1, 6, dtype=np.float64)
    a = rng.uniform(-1.0, 1.0, (k, 5)) * ell
    b = rng.uniform(-1.0, 1.0, (k, 5)) * ell
    period = 10.0
    omega = 2 * np.pi / period * ell
    # as a FourierMotion its "start" is q(0): the series' offset q0 is the given start
    motion = FourierMotion(start - (b / omega).sum(axis=1), a, b, period, ell)
    t = np.linspace(0.0, period, 10001)
    q, qd, qdd = motion.sample(t, 2)
    dq = q - start
    with np.errstate(divide='ignore', invalid='ignore'):
        ratios = np.stack([
            np.where(dq.max(axis=0) > 0, (limits.upper - start) / dq.max(axis=0), np.inf),
            np.where(dq.min(axis=0) < 0, (start - limits.lower) / -dq.min(axis=0), np.inf),
            limits.velocity / np.abs(qd).max(axis=0),
            limits.acceleration / np.abs(qdd).max(axis=0),
        ])  # fmt: skip
    f = np.min(ratios, axis=0)
    f = np.where(np.isfinite(f), f, 1.0)
    a, b = a * f[:, None], b * f[:, None]
    return FourierMotion(start - (b / omega).sum(axis=1), a, b, period, ell)


def prediction_of(
    chain: Chain,
    motion: Sampled,
    body: InertialParameters,
    noise: WrenchNoise,
    *,
    duration: float | None = None,
    rate: float = 50.0,
    gravity: ArrayLike = GRAVITY,
) -> Prediction:
    """:func:`predict` of a motion over ``duration`` (default its own) sampled at ``rate``."""
    samples, w = _samples(motion, motion.duration if duration is None else duration, rate)
    return predict(information(chain, samples, w, body, noise, gravity), body)
