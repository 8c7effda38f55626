"""Does the rigid-body model fit? The residual against the noise the data themselves show,
and the likely causes when it does not (docs/method.md §3.16).

Symbols (body form, :mod:`fayet_ros.core.sums`): a filtered sample k has ``Psi_k``, ``Gamma_k``;
its residual at the estimate ``Z = H + K`` is the wrench ``r_k = wrench(A(H) + K - Gamma_k)``
(torque, force); ``J = 1/2 ∫ |r|^2 dt``.

- The fit (:func:`check_fit`): ``residual_ratio = sqrt((ms_F / σ_F^2 + ms_M / σ_M^2) / 2)``,
  ms the mean square residual per axis (from J's torque and force parts), σ the predicted
  noise per axis (:class:`ResidualNoise`, :mod:`fayet_ros.preprocess.noise`) plus a floor of
  ``FLOOR`` of the wrench's own RMS (the model's accuracy on noise-free data: finite
  differences, the filter's edge). It fits when the ratio is below ``FIT_RATIO``.
- When it does not, each usual suspect that the sums can test is tried (the same sums
  re-solved, no data kept): the sensor's offset (with ``--bias zero``), its sign (the
  unconstrained mass negative), a clock offset (when not estimated); the settings are checked
  (``|g|``, ``--cutoff 0``, gravity's direction: :mod:`fayet_ros.core.gravity`); the ones that
  need the data again (the wrench's frame, another gravity) are the adapters'
  (:func:`fayet_ros.pipeline.offline.identify_bag`).

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.estimator import Estimator
from fayet_ros.core.fayet import fayet_body, wrench_from_gamma
from fayet_ros.core.gravity import (
    _gravity_suspect,
    earth_gravity,
)
from fayet_ros.core.layout import Layout
from fayet_ros.core.solvers import SolverSettings, solve, solve_with_lag
from fayet_ros.core.sums import FayetSums

__all__ = ['FIT_RATIO', 'FLOOR', 'Fit', 'ResidualNoise', 'check_fit', 'sample_residuals']

#: The model fits when the residual is below this many times the noise: above what good
#: recordings give, below what misuses give (test/test_fit.py).
FIT_RATIO = 3.0

#: The residual floor, a fraction of the wrench's RMS per axis: what the model leaves on
#: noise-free data, with a margin.
FLOOR = 2e-4

#: The poses' noise in the residual above this fraction of the wrench's RMS makes the fit
#: fail: it is noise in the regressor, whose bias (its power over the signal's) least
#: squares cannot see in its residual (0.03: a bias of about 0.1 %)
POSE_NOISE = 0.03


@dataclass(frozen=True)
class ResidualNoise:
    """The noise predicted in the residual, per axis: ``force`` [N], ``torque`` [N m]; the
    poses' share of its power (0..1) and the poses' part alone (``pose_force``,
    ``pose_torque``): noise in the regressor, which biases least squares towards zero by
    about its power over the signal's (errors in variables)."""

    force: float
    torque: float
    pose_share: float
    pose_force: float = 0.0
    pose_torque: float = 0.0


@dataclass(frozen=True)
class Fit:
    """Whether the model fits (module docstring). ``residual`` and ``noise``: (force [N],
    torque [N m]) RMS per axis, of the residual and as predicted (floor included);
    ``causes``: short names of what explains the misfit (``offset``, ``sign``, ``clock``,
    ``gravity``, ``cutoff``, ``frame``, ``contact``, ``change``), ``warnings``: the lines
    for the user."""

    ok: bool
    residual_ratio: float
    warnings: tuple[str, ...] = ()
    residual: tuple[float, float] = (float('nan'), float('nan'))
    noise: tuple[float, float] = (float('nan'), float('nan'))
    pose_noise_share: float = 0.0
    causes: tuple[str, ...] = ()

    def with_warning(self, cause: str, line: str) -> Fit:
        return Fit(
            self.ok, self.residual_ratio, (*self.warnings, line), self.residual, self.noise,
            self.pose_noise_share, (*self.causes, cause),
        )  # fmt: skip

    def without(self, cause: str) -> Fit:
        """The fit without the warnings of ``cause`` (a suspect that a test has settled)."""
        # a warning of no cause (the first of a fit that cannot be judged) is kept
        named = [*self.causes, *[''] * (len(self.warnings) - len(self.causes))]
        kept = [(c, w) for c, w in zip(named, self.warnings, strict=True) if c != cause]
        return replace(
            self, warnings=tuple(w for _, w in kept), causes=tuple(c for c, _ in kept if c)
        )


def residual_ratio(
    sums: FayetSums, J_parts: tuple[float, float], noise: tuple[float, float]
) -> float:
    T = sums.duration
    ms_M, ms_F = (max(2.0 * j, 0.0) / (3.0 * T) for j in J_parts)
    sF, sM = noise
    return math.sqrt(0.5 * (ms_F / sF**2 + ms_M / sM**2))


def _noise_with_floor(
    sums: FayetSums, noise: ResidualNoise, Z: NDArray[np.float64]
) -> tuple[float, float]:
    """The predicted noise per axis plus the floor: ``FLOOR`` of the wrench's RMS, torque
    and force converted by the body's RMS radius about A, ``L = sqrt(tr(H_3x3) / m)`` (a
    pure force at A has no torque, yet a torque residual)."""
    T = sums.duration
    rms_F = math.sqrt(max(2.0 * sums.c_force, 0.0) / (3.0 * T))
    rms_M = math.sqrt(max(2.0 * sums.c_torque, 0.0) / (3.0 * T))
    H = 0.5 * (Z + Z.T)
    m = float(H[3, 3])
    L = math.sqrt(max(float(np.trace(H[:3, :3])), 0.0) / m) if m > 0 else 0.0
    L = max(L, 1e-3)
    tiny = 1e-12
    return (
        math.hypot(noise.force, FLOOR * math.hypot(rms_F, rms_M / L)) + tiny,
        math.hypot(noise.torque, FLOOR * math.hypot(rms_M, rms_F * L)) + tiny,
    )


def least_squares(
    sums: FayetSums, layout: Layout, Z0: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """The plain least-squares Z of the sums (the paper's CG, run to convergence: exact in
    the layout's n steps), without the estimator's force weighting, barrier or prior: the
    what-ifs of the causes, the reference of the screening, a new body's test."""
    return solve(sums, Z0, layout=layout, settings=SolverSettings()).Z


def _least_squares_J(sums: FayetSums, layout: Layout) -> tuple[NDArray, tuple[float, float]]:
    Z = least_squares(sums, layout)
    return Z, sums.J_parts(Z)


def reference_fit(
    sums: FayetSums, Z: NDArray[np.float64], noise: ResidualNoise
) -> tuple[bool, tuple[float, float]]:
    """Whether Z fits the sums (the ratio below ``FIT_RATIO``, the poses' noise small), and
    the noise per axis (force, torque) with the floor: the screening's reference."""
    ratio, sigma, noisy_poses = _judge(sums, Z, noise)
    return ratio < FIT_RATIO and not noisy_poses, sigma


def _judge(
    sums: FayetSums, Z: NDArray[np.float64], noise: ResidualNoise
) -> tuple[float, tuple[float, float], bool]:
    """The residual ratio of Z, the noise per axis it is taken against (floor included),
    and whether the poses' noise is too large for least squares (module docstring)."""
    sigma = _noise_with_floor(sums, noise, Z)
    rms_F = math.sqrt(max(2.0 * sums.c_force, 0.0) / (3.0 * sums.duration))
    return (
        residual_ratio(sums, sums.J_parts(Z), sigma),
        sigma,
        noise.pose_force > POSE_NOISE * rms_F,
    )


def check_fit(
    est: Estimator,
    noise: ResidualNoise,
    *,
    gravity: tuple[float, float, float],
    cutoff: float,
    auto_sign: bool,
    wrench_sign: float,
    measured_gravity: NDArray[np.float64] | None = None,
    sign_reversed: bool = False,
) -> Fit:
    """The fit of the estimator's current estimate (module docstring); the causes the sums
    can test when it does not fit. ``measured_gravity``: what the mean force says with the
    wrench's sign as set (:meth:`ForceMean.gravity`), ``sign_reversed``: the sums' samples
    were flipped by ``auto_sign``; for the suspect of gravity's direction."""
    Z = est.Z
    sums = est.data
    if Z is None or sums.duration <= 0:
        return Fit(False, float('nan'), ('no estimate to check',))
    ratio, sigma, noisy_poses = _judge(sums, Z, noise)
    J_M, J_F = sums.J_parts(Z)
    T = sums.duration
    residual = (math.sqrt(max(2 * J_F, 0) / (3 * T)), math.sqrt(max(2 * J_M, 0) / (3 * T)))
    rms_F = math.sqrt(max(2.0 * sums.c_force, 0.0) / (3.0 * T))
    fit = Fit(ratio < FIT_RATIO and not noisy_poses, ratio, (), residual, sigma, noise.pose_share)
    if fit.ok:
        return fit
    head = f'the fit is {ratio:.0f}x the noise'
    if noisy_poses:
        head = (
            f"the poses' noise is {100 * noise.pose_force / rms_F:.0f} % of the force in the "
            'residual (least squares is then biased, whatever the fit)'
        )
    g = float(np.linalg.norm(gravity))
    if not earth_gravity(gravity):
        fit = fit.with_warning(
            'gravity',
            f"{head}; the gravity set has |g| = {g:.2f} m/s^2, not the Earth's 9.81: check "
            '--gravity (node: gravity), in the base frame, z up: 0 0 -9.81',
        )
    if noisy_poses and cutoff > 0:
        fit = fit.with_warning(
            'pose_noise',
            f'{head}: lower --cutoff (now {cutoff:g} Hz), or make the poses less noisy',
        )
    if cutoff == 0:
        fit = fit.with_warning(
            'cutoff',
            f'{head}, {100 * noise.pose_share:.0f} % of the predicted noise from the poses: '
            'without a low-pass (--cutoff 0) the twice-differentiated pose noise swamps the '
            'accelerations; use a cutoff (default 4 Hz)',
        )
    if not est.layout.bias:
        fit = _offset_cause(fit, sums, sigma, head)
    if not auto_sign:
        fit = _sign_cause(fit, sums, est.layout, sigma, head, wrench_sign)
    if not est.settings.lag and est.sums.a > 0:
        fit = _clock_cause(fit, est, sigma, head)
    suspect = _gravity_suspect(
        head, np.asarray(gravity, dtype=np.float64), measured_gravity,
        auto_sign=auto_sign, reversed_=sign_reversed,
    )  # fmt: skip
    if suspect is not None and not fit.causes:
        fit = fit.with_warning('gravity', suspect)
    return fit


def _offset_cause(fit: Fit, sums: FayetSums, sigma: tuple[float, float], head: str) -> Fit:
    """The fit with the cause 'offset' when a sensor bias estimated makes it fit."""
    _, J = _least_squares_J(sums, Layout(bias=True))
    r = residual_ratio(sums, J, sigma)
    if r < FIT_RATIO:
        fit = fit.with_warning(
            'offset',
            f'{head}; with a sensor offset estimated it fits ({r:.1f}x): the sensor is '
            'not zeroed (use --bias estimate / bias: estimate)',
        )
    return fit


def _sign_cause(
    fit: Fit,
    sums: FayetSums,
    layout: Layout,
    sigma: tuple[float, float],
    head: str,
    wrench_sign: float,
) -> Fit:
    """The fit with the cause 'sign' when the wrench's sign flipped makes it fit (the plain
    least squares then has a negative mass)."""
    Zu, Ju = _least_squares_J(sums, layout)
    if Zu[3, 3] < 0 and residual_ratio(sums, Ju, sigma) < FIT_RATIO:
        use = '--wrench-sign body' if wrench_sign < 0 else '--wrench-sign reaction'
        fit = fit.with_warning(
            'sign',
            f"{head}; with the wrench's sign flipped it fits: the sensor reports the "
            f'{"load on the body" if wrench_sign < 0 else "reaction"} (use {use} or auto / '
            f'wrench_sign: {-int(wrench_sign)})',
        )
    return fit


def _clock_cause(fit: Fit, est: Estimator, sigma: tuple[float, float], head: str) -> Fit:
    """The fit with the cause 'clock' when a clock offset of the wrench estimated makes it
    fit, or fit far better."""
    lagged = solve_with_lag(
        est.sums, None, None, layout=est.layout, settings=est.settings.solver,
        max_lag=est.settings.max_lag,
    )  # fmt: skip
    shifted = est.sums.shifted(lagged.lag)
    r = residual_ratio(shifted, shifted.J_parts(lagged.result.Z), sigma)
    # first order in the lag (M50): a large offset is not removed, only much reduced
    if r < FIT_RATIO or (r < fit.residual_ratio / 4 and abs(lagged.lag) > 1e-3):
        fit = fit.with_warning(
            'clock',
            f'{head}; with the wrench stamps {1e3 * lagged.lag:.1f} ms late it fits '
            f'{"" if r < FIT_RATIO else "far better "}({r:.1f}x): use --time-offset auto '
            '(node: time_offset: auto)',
        )
    return fit


def sample_residuals(
    Psi: NDArray[np.float64],
    Gamma: NDArray[np.float64],
    Z: NDArray[np.float64],
    dGamma: NDArray[np.float64] | None = None,
    lag: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(torque (n, 3), force (n, 3)) residuals ``A(H) + K - Gamma`` (the wrench at ``lag``
    s later: ``Gamma + lag dGamma``) of samples (n, 4, 4)."""
    H = 0.5 * (Z + Z.T)
    K = 0.5 * (Z - Z.T)
    G = Gamma if dGamma is None or not lag else Gamma + lag * dGamma
    return wrench_from_gamma(fayet_body(H, Psi) + K - G)


def model_wrench(Psi: NDArray[np.float64], Z: NDArray[np.float64]) -> NDArray[np.float64]:
    """The wrench (n, 6: torque, force) that the body ``H = sym(Z)`` explains at ``Psi``
    (without the bias)."""
    M, F = wrench_from_gamma(fayet_body(0.5 * (Z + Z.T), Psi))
    return np.concatenate([M, F], axis=1)
