"""The motion that maximises the information of the identification under the robot's limits
(docs/method.md §8): the criterion of :mod:`fayet_ros.excite.information` minimised by SLSQP over
the free coefficients of a Fourier motion, the limits as smooth maxima over a grid.

- the motion: :class:`~fayet_ros.excite.fourier.FourierMotion` at rest at both ends,
  ``θ`` its free coefficients (:class:`~fayet_ros.excite.fourier.RestToRest`); limits at
  every instant: each joint's position within ``[lower, upper]``, ``|qd| <= V``,
  ``|qdd| <= A``, B's origin above ``min_height`` (z in W); in the optimiser as smooth
  maxima over a grid of ``check_rate``, ``smax(f) = max f + log Σ exp(β (f - max f)) / β``
  (never below the grid's maximum); the result is then checked densely
  (:func:`fayet_ros.excite.limits.check_limits`)

Numpy and scipy (``scipy.optimize``); no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.excite.fourier import FourierMotion, RestToRest, basis
from fayet_ros.excite.information import (
    GRAVITY,
    PSI_ROWS,
    DesignError,
    Prediction,
    Regressor,
    Sequence4,
    WrenchNoise,
    criterion_of,
    information,
    payload_guess,
    predict,
    psi_of,
)
from fayet_ros.excite.limits import LimitCheck, Limits, Sampled, check_limits, lowest_height
from fayet_ros.excite.motion import body_motion, position_jacobian
from fayet_ros.robot.model import Chain

__all__ = ['DesignSettings', 'Design', 'design_motion', 'example_motion', 'prediction_of']


# The smooth maximum's sharpness, per unit of the limit: sharper stalls SLSQP, softer designs
# worse motions; its overestimate of the maximum the polish gives back
_SHARPNESS = 60.0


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
        self.criterion = criterion_of(settings.criterion, body)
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
        # <E, G> = vec(Psi) . (PSI_ROWS vec E[:, :10]) - vec(dPsi) . (PSI_ROWS vec(E[:, 16] h0^T))
        E = (self.rows[None, :, None] * G) @ D  # (m, 6, 17)
        e_psi = E[:, :, :10].reshape(m, 60) @ PSI_ROWS.T  # (m, 16)
        e_dpsi = -(E[:, :, 16:17] * self.regressor.h0[None, None, :]).reshape(m, 60) @ PSI_ROWS.T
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
        if lowest_height(chain, start + mid * dq, limits, t[1] - t[0])[0] >= limits.min_height:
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
    from scipy.optimize import minimize  # slow to import: only when a motion is designed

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
    crit = criterion_of(settings.criterion, body)(info)[0]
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
