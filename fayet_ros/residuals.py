"""Does the rigid-body model fit? The residual against the noise the data themselves show,
the likely causes when it does not, and the screening of contacts and payload changes
(docs/method.md §3.16).

Symbols (body form, :mod:`fayet_ros.sums`): a filtered sample k has ``Psi_k``, ``Gamma_k``;
its residual at the estimate ``Z = H + K`` is the wrench ``r_k = wrench(A(H) + K - Gamma_k)``
(torque, force); ``J = 1/2 ∫ |r|^2 dt``.

- The noise the data show (:class:`NoiseMeter`): from the raw streams, per channel, the
  fourth differences ``d = x_{n-2} - 4 x_{n-1} + 6 x_n - 4 x_{n+1} + x_{n+2}``: for white
  noise of σ, ``var d = 70 σ^2``, while the motion's share is ``x'''' dt^4`` (1e-6 of a
  position at 200 Hz): ``σ = 1.4826 MAD(d) / √70`` (the MAD ignores spikes and jumps).
- What that noise leaves in the residual of the filtered samples (:func:`predicted_noise`):
  the wrench's noise averaged over each pose interval and low-passed (gain ``Σ h_k^2``), the
  pose noise twice differentiated and low-passed (``Σ k2_k^2``, ``k2`` the stencil, the
  interval mean and the FIR in one kernel) times the body's mass, COM and inertia, and the
  orientation noise's tilt of gravity (``Σ k0_k^2``). ``pose_noise_share``: the poses' part
  of the predicted residual power.
- The fit (:func:`check_fit`): ``residual_ratio = sqrt((ms_F / σ_F^2 + ms_M / σ_M^2) / 2)``,
  ms the mean square residual per axis (from J's torque and force parts), σ the predicted
  noise per axis plus a floor of ``FLOOR`` of the wrench's own RMS (the model's accuracy on
  noise-free data: finite differences, the filter's edge). It fits when the ratio is below
  ``FIT_RATIO``. When it does not, each usual suspect that the sums can test is tried (the
  same sums re-solved, no data kept): the sensor's offset (with ``--bias zero``), its sign
  (the unconstrained mass negative), a clock offset (when not estimated); the settings are
  checked (``|g|``, ``--cutoff 0``); the ones that need the data again (the wrench's frame,
  gravity's direction) are the adapters' (:func:`fayet_ros.offline.identify_bag`).
- Gravity's direction (:class:`ForceMean`): the mean of the measured force turned into W,
  ``mean(R F) = m (Δv_G / T - gravity) + mean(R) b`` (Newton for the COM G; b the sensor's
  offset in B), points against gravity for a recording between two rests with a zeroed
  sensor. Gravity enters every sample (``Psi = [[R^T R_dd, R^T (T_dd - gravity)], [0, 0]]``):
  Psi is affine in it, and so the sums of another gravity are exact polynomials of the
  recorded ones, but only with ~200 more running sums of the low-passed ``R^T`` against Psi,
  Gamma and itself carried through every stage; so a candidate direction is tested on the
  samples made again (the adapters'), and a misfit that no other cause explains names
  gravity as a suspect when the measured direction is more than ``SUSPECT_ANGLE`` from the
  one set (:func:`gravity_candidates`: the axes of W and the measured direction, nearest the
  measured one first).
- Contacts and payload changes (:class:`ResidualMonitor`): each new sample's residual at the
  last estimate that fits, normalised, ``z_k = mean_i (r_ki / σ_i)^2`` (about 1 under the
  model). A run with ``z > Z_ON`` begins a suspect; the samples from ``MARGIN`` before it are
  held out of the sums; the run ends after ``QUIET`` s below ``Z_OFF``. A run of less than
  ``BLIP`` s goes back into the sums; a longer one was a contact (its samples counted
  ``contact``). While it lasts, once ``CLEAN`` s of samples lie a whole filter span past its
  start (their filter windows hold no sample from before it), a new body is fitted to them
  (the bias kept): if it explains them (ratio < ``FIT_RATIO``) where the old one does not,
  the payload changed (a generalized likelihood ratio test: the new body's residual against
  the old's); a push, an external wrench that no rigid body explains as the body turns,
  does not pass. False alarms: ``z > Z_ON`` held for ``BLIP`` s is a 5σ excursion of a
  filtered noise whose correlation time is about 1 / (2 cutoff); at the bundled noise levels
  none in 3 x 10 minutes (test_residuals.py).

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math

import numpy as np
from numpy.typing import NDArray

from fayet_ros.estimator import Estimator
from fayet_ros.fayet import fayet_body, wrench_from_gamma
from fayet_ros.inertia import InertialParameters
from fayet_ros.layout import INERTIAL, Layout
from fayet_ros.rotations import quaternion_to_matrix
from fayet_ros.solvers import SolverSettings, solve, solve_with_lag
from fayet_ros.stages.derivatives import stencil_offsets, stencil_weights
from fayet_ros.stages.records import Samples, concat
from fayet_ros.stages.stats import median
from fayet_ros.sums import FayetSums

__all__ = [
    'FIT_RATIO',
    'FLOOR',
    'Fit',
    'ForceMean',
    'NoiseMeter',
    'SUSPECT_ANGLE',
    'earth_gravity',
    'format_vector',
    'gravity_candidates',
    'NoiseLevels',
    'ResidualNoise',
    'predicted_noise',
    'check_fit',
    'sample_residuals',
    'ResidualMonitor',
    'Screened',
]

#: The model fits when the residual is below this many times the noise (good recordings:
#: 0.3-1.2; every tested misuse: 5-700).
FIT_RATIO = 3.0
#: The residual floor, a fraction of the wrench's RMS per axis: what the model leaves on
#: noise-free data (measured on the bundled clean bag: 2e-5 of it).
FLOOR = 2e-4
#: The poses' noise in the residual above this fraction of the wrench's RMS makes the fit
#: fail: it is noise in the regressor, whose bias (its power over the signal's) least
#: squares cannot see in its residual (0.03: a bias of about 0.1 %)
POSE_NOISE = 0.03
#: Orientation noise [rad] below which it is not measured (float rounding of unit quaternions).
_MIN_SIGMA = 1e-9
# Fourth differences: Σ c^2 of (1, -4, 6, -4, 1); the MAD of a normal variable is 0.6745 σ
_D4 = np.array([1.0, -4.0, 6.0, -4.0, 1.0])
_D4_GAIN = math.sqrt(70.0)
_MAD = 1.482602218505602
# |g| outside this is not the Earth's [m/s^2]
_EARTH = (9.7, 9.9)
#: A misfit names gravity as a suspect when the measured direction is this far from the one
#: set [deg] (a correct one: within a few degrees, the sensor's offset and the motion aside)
SUSPECT_ANGLE = 60.0
# A measured direction this near an axis of W [deg] is that axis (what a user types)
_AXIS = 2.0
# Candidates this far from the measured line [deg] are not tried: they cannot fit
_CANDIDATE = 60.0
# A wrench is turned by the pose nearest its stamp when one lies this near [ns]
_MAX_FORCE = 1e6  # N
_MATCH_NS = 50_000_000


def _mad_sigma(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Per column of x (n, k): σ of its white noise from the fourth differences; and n - 4."""
    if x.shape[0] < 9:
        return np.zeros(x.shape[1]), 0
    d4 = x[:-4] - 4 * x[1:-3] + 6 * x[2:-2] - 4 * x[3:-1] + x[4:]
    med = median(d4, axis=0)
    return _MAD * median(np.abs(d4 - med), axis=0) / _D4_GAIN, d4.shape[0]


@dataclass(frozen=True)
class NoiseLevels:
    """White-noise σ of the raw streams, per axis: ``position`` [m], ``orientation`` [rad],
    ``force`` [N], ``torque`` [N m]; and their rates [Hz] (nan while unknown)."""

    position: float = 0.0
    orientation: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    pose_rate: float = float('nan')
    wrench_rate: float = float('nan')


class NoiseMeter:
    """The noise of the raw pose and wrench streams, from their fourth differences
    (module docstring), averaged over every chunk it was given (variance weighted by the
    differences each gave). Chunks are sorted by stamp; a chunk of fewer than 9 samples
    says nothing."""

    def __init__(self) -> None:
        self._var = np.zeros(4)  # Σ n σ^2: position, orientation, force, torque
        self._n = np.zeros(4)
        # per stream: Σ (median step [s] x steps) and Σ steps over the chunks
        self._rate_steps = {'pose': [0.0, 0], 'wrench': [0.0, 0]}

    def _ordered(
        self, kind: str, stamps: NDArray[np.int64], values: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The finite rows of a chunk in stamp order; the stream's rate counted."""
        order = np.argsort(stamps, kind='stable')
        stamps, values = stamps[order], values[order]
        ok = np.all(np.isfinite(values), axis=1)
        steps = np.diff(stamps[ok])
        steps = steps[steps > 0]
        if steps.size:
            acc = self._rate_steps[kind]
            acc[0] += float(median(steps)) * steps.size * 1e-9
            acc[1] += int(steps.size)
        return values[ok]

    def add_poses(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Poses (n,) int ns and (n, 7) positions and quaternions x, y, z, w."""
        if stamps.size < 9:
            return
        values = self._ordered('pose', stamps, values)
        q = values[:, 3:7]
        norms = np.linalg.norm(q, axis=1, keepdims=True)
        q = q / np.where(norms > 0, norms, 1.0)
        # one hemisphere: each quaternion the sign nearer its predecessor
        flips = np.concatenate([[1.0], np.sign(np.einsum('ij,ij->i', q[1:], q[:-1]))])
        flips[flips == 0] = 1.0
        q = q * np.cumprod(flips)[:, None]
        sp, n = _mad_sigma(values[:, :3])
        sq, _ = _mad_sigma(q)
        # q -> q (1, δφ/2): |δq|^2 = |δφ|^2 / 4, so 3 σ_θ^2 / 4 = Σ_i σ_qi^2
        self._add(0, float(np.mean(sp**2)), n)
        self._add(1, 4.0 / 3.0 * float(np.sum(sq**2)), n)

    def add_wrenches(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Wrenches (n,) int ns and (n, 6) forces and torques."""
        if stamps.size < 9:
            return
        s, n = _mad_sigma(self._ordered('wrench', stamps, values))
        self._add(2, float(np.mean(s[:3] ** 2)), n)
        self._add(3, float(np.mean(s[3:] ** 2)), n)

    def _add(self, i: int, var: float, n: int) -> None:
        if n > 0 and math.isfinite(var):
            self._var[i] += n * var
            self._n[i] += n

    @property
    def measured(self) -> bool:
        """Whether both streams have given their noise (the fit can be judged)."""
        return bool(np.all(self._n > 0))

    @property
    def levels(self) -> NoiseLevels:
        s = np.sqrt(np.divide(self._var, self._n, out=np.zeros(4), where=self._n > 0))

        def rate(kind: str) -> float:
            total, count = self._rate_steps[kind]
            return count / total if total > 0 else float('nan')

        return NoiseLevels(
            float(s[0]), float(s[1]), float(s[2]), float(s[3]), rate('pose'), rate('wrench')
        )


class ForceMean:
    """The mean measured force in W (module docstring): at each pose, the force of the finite
    wrench nearest its stamp (none within 50 ms: left out) turned by the pose's rotation,
    or taken as it is when it is in world axes. Chunks in any order; memory O(1)."""

    def __init__(self) -> None:
        self._sum = np.zeros(3)  # Σ R F over the poses counted [N], recorded sign
        self.count = 0

    def add(
        self,
        pose_stamps: NDArray[np.int64],
        poses: NDArray[np.float64],
        wrench_stamps: NDArray[np.int64],
        wrenches: NDArray[np.float64],
        *,
        world: bool,
    ) -> None:
        """Poses (n,) int ns and (n, 7) positions and quaternions x, y, z, w; wrenches (m,)
        int ns and (m, 6) forces and torques, in B axes (``world``: in W axes)."""
        forces = wrenches[:, :3]
        # finite and of a size a sensor measures (a flipped exponent is no force; the spike
        # gate drops it from the samples, and here it would swamp the mean)
        ok = np.all(np.abs(forces) < _MAX_FORCE, axis=1)
        forces, ws = forces[ok], wrench_stamps[ok]
        if world:
            self._sum += forces.sum(axis=0)
            self.count += int(forces.shape[0])
            return
        q = poses[:, 3:7]
        norms = np.linalg.norm(q, axis=1)
        good = np.all(np.isfinite(q), axis=1) & (norms > 0.5) & (norms < 1.5)
        ps, q = pose_stamps[good], q[good]
        if not (ps.size and ws.size):
            return
        if np.any(np.diff(ws) < 0):
            order = np.argsort(ws, kind='stable')
            ws, forces = ws[order], forces[order]
        # the nearer of the wrenches on either side of each pose (one per pose: the pose
        # rate is plenty for a mean, and one rotation per pose)
        hi = np.clip(np.searchsorted(ws, ps), 0, ws.size - 1)
        lo = np.maximum(hi - 1, 0)
        near = np.where(np.abs(ws[lo] - ps) < np.abs(ws[hi] - ps), lo, hi)
        close = np.abs(ws[near] - ps) <= _MATCH_NS
        if not np.any(close):
            return
        R = quaternion_to_matrix(q[close])
        self._sum += np.einsum('nij,nj->i', R, forces[near[close]])  # Σ R F
        self.count += int(np.count_nonzero(close))

    def gravity(self, magnitude: float, sign: float) -> NDArray[np.float64] | None:
        """The gravity [m/s^2] of ``magnitude`` that the mean force points against, for the
        wrench taken with ``sign`` (+1: what acts on the body, -1: the reaction); None
        before any wrench was counted, for a magnitude or a mean force of zero."""
        if self.count == 0 or not magnitude > 0:
            return None
        mean = sign * self._sum / self.count
        norm = float(np.linalg.norm(mean))
        if not (norm > 0 and math.isfinite(norm)):
            return None
        return -magnitude * mean / norm


def _angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """The angle [deg] between two vectors (not zero)."""
    c = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return math.degrees(math.acos(min(max(c, -1.0), 1.0)))


def earth_gravity(gravity: NDArray[np.float64] | tuple[float, ...]) -> bool:
    """Whether a gravity vector [m/s^2] has the Earth's magnitude."""
    return _EARTH[0] <= float(np.linalg.norm(gravity)) <= _EARTH[1]


def gravity_candidates(
    gravity: NDArray[np.float64] | tuple[float, ...], measured: NDArray[np.float64] | None
) -> list[NDArray[np.float64]]:
    """The gravities to try when the one set does not fit (module docstring): ±x, ±y, ±z of
    W at its magnitude and, unless within 2 deg of one of them, the measured direction and
    its opposite (the wrench's sign may have been decided under the wrong gravity), the one
    set left out. With a measured direction: those within 60 deg of its line, the nearest
    first; without: the opposite of the set first."""
    g = np.asarray(gravity, dtype=np.float64)
    size = float(np.linalg.norm(g))
    axes = [sign * size * e for e in np.eye(3) for sign in (1.0, -1.0)]
    found = list(axes)
    if measured is not None:
        found += [v for v in (measured, -measured) if all(_angle(v, a) > _AXIS for a in axes)]
    found = [c for c in found if _angle(c, g) > _AXIS]
    if measured is None:
        return sorted(found, key=lambda c: float(c @ g))
    cos = [float(c @ measured) / (size * float(np.linalg.norm(measured))) for c in found]
    ranked = sorted(zip(cos, found, strict=True), key=lambda cv: (-abs(cv[0]), -cv[0]))
    limit = math.cos(math.radians(_CANDIDATE))
    return [c for k, c in ranked if abs(k) >= limit]


def format_vector(v: NDArray[np.float64] | tuple[float, ...]) -> str:
    """A vector as a user types it after ``--gravity`` (``0 0 -9.81``)."""
    return ' '.join(f'{float(x) + 0.0:.4g}' for x in v)


def _gravity_suspect(
    head: str,
    gravity: NDArray[np.float64],
    measured: NDArray[np.float64] | None,
    *,
    auto_sign: bool,
    reversed_: bool,
) -> str | None:
    """A misfit's line naming gravity from the mean force alone (module docstring). The sums
    took the wrench with some sign and the gravity set, and they do not fit. If the mean force
    under that sign points more than ``SUSPECT_ANGLE`` away from the gravity set, the
    gravities it points against are named, with the sign as set and, when ``auto_sign`` chose
    it (it chooses wrongly under a wrong gravity), reversed. If it agrees only because
    ``auto_sign`` reversed the wrench, the other reading (the sign as set, the gravity it
    says) is named as a condition: a sensor that reports the reaction looks the same."""
    if measured is None or not earth_gravity(gravity):
        return None
    used = -measured if reversed_ else measured  # under the sums' sign
    if _angle(used, gravity) > SUSPECT_ANGLE:
        options = [_nearest_axis(measured)] + ([_nearest_axis(-measured)] if auto_sign else [])
        options = [g for g in options if _angle(g, gravity) > _AXIS]
        if not options:
            return None
        other = (
            f' ({format_vector(options[1])} if the sensor reports the other sign)'
            if len(options) > 1
            else ''
        )
        return (
            f'{head}; gravity: the mean measured force points {_angle(used, gravity):.0f} deg '
            f'away from the {format_vector(gravity)} set, as gravity '
            f'{format_vector(options[0])} would{other}: check --gravity (node: gravity), in '
            'the base frame (fayet_identify tries the candidates on a recording)'
        )
    if reversed_ and _angle(measured, gravity) > SUSPECT_ANGLE:
        return (
            f"{head}; gravity: the wrench's sign was found reversed and the fit still fails: "
            'if the sensor reports the load on the body (the sign as set), the mean measured '
            f'force says gravity {format_vector(_nearest_axis(measured))}, not the '
            f'{format_vector(gravity)} set: check --gravity (node: gravity)'
        )
    return None


def _nearest_axis(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """The axis of W nearest g (within 10 deg) at its magnitude, else g itself."""
    size = float(np.linalg.norm(g))
    axis = min(
        (sign * size * e for e in np.eye(3) for sign in (1.0, -1.0)),
        key=lambda a: _angle(a, g),
    )
    return axis if _angle(axis, g) <= 10.0 else g


def kernels(
    taps: NDArray[np.float64] | None, stencil: int, rate: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(k0, k2)``: the kernels from a pose sample to the filtered samples, of the value
    (the interval mean then the FIR) and of the second derivative (the stencil without
    its centre, the interval mean, the FIR) [per s^2], on the uniform grid of ``rate``."""
    h = np.ones(1) if taps is None else np.asarray(taps, dtype=np.float64)
    box = np.array([1.0, 22.0, 1.0]) / 24.0
    offsets = stencil_offsets(stencil)
    weights = stencil_weights(offsets / rate)
    st = np.zeros(2 * stencil + 1)
    st[offsets + stencil] = weights
    k0 = np.convolve(box, h)
    return k0, np.convolve(np.convolve(st, box), h)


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


def predicted_noise(
    levels: NoiseLevels,
    taps: NDArray[np.float64] | None,
    stencil: int,
    body: InertialParameters | None,
    gravity: float,
) -> ResidualNoise:
    """The residual's noise per axis under the model (module docstring), for a body of
    these parameters (None: the wrench's noise alone) under ``gravity`` [m/s^2]."""
    fs, fw = levels.pose_rate, levels.wrench_rate
    if not (math.isfinite(fs) and fs > 0):
        return ResidualNoise(0.0, 0.0, 0.0)
    k0, k2 = kernels(taps, stencil, fs)
    h = np.ones(1) if taps is None else np.asarray(taps)
    # the wrench: each pose interval averages fw / fs samples; then the FIR
    per_interval = min(1.0, fs / fw) if math.isfinite(fw) and fw > 0 else 1.0
    gain = float(h @ h) * per_interval
    wF, wM = levels.force**2 * gain, levels.torque**2 * gain
    pF = pM = 0.0
    if body is not None:
        m, c = body.mass, np.asarray(body.com)
        c2 = float(c @ c)
        I_A = np.asarray(body.inertia) + m * (c2 * np.eye(3) - np.outer(c, c))
        a2 = levels.position**2 * float(k2 @ k2)  # linear acceleration, per axis
        al2 = levels.orientation**2 * float(k2 @ k2)  # angular acceleration, per axis
        tilt2 = levels.orientation**2 * float(k0 @ k0)  # gravity's direction, per axis
        # F = m (a - g_B) + m (α × c + ...): per axis, a cross product with an isotropic
        # noise keeps 2/3 of |v|^2 σ^2
        pF = m * m * (a2 + 2 / 3 * gravity**2 * tilt2 + 2 / 3 * c2 * al2)
        # M = I_A α + m c × (a - g_B)
        pM = float(np.sum(I_A**2)) / 3 * al2 + m * m * c2 * 2 / 3 * (a2 + gravity**2 * tilt2)
    total = wF + pF + wM + pM
    share = (pF + pM) / total if total > 0 else 0.0
    return ResidualNoise(
        math.sqrt(wF + pF), math.sqrt(wM + pM), share, math.sqrt(pF), math.sqrt(pM)
    )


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


def _ratio(sums: FayetSums, J_parts: tuple[float, float], noise: tuple[float, float]) -> float:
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
    return _ratio(sums, sums.J_parts(Z), sigma), sigma, noise.pose_force > POSE_NOISE * rms_F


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
        _, J = _least_squares_J(sums, Layout(bias=True))
        r = _ratio(sums, J, sigma)
        if r < FIT_RATIO:
            fit = fit.with_warning(
                'offset',
                f'{head}; with a sensor offset estimated it fits ({r:.1f}x): the sensor is '
                'not zeroed (use --bias estimate / bias: estimate)',
            )
    Zu, Ju = _least_squares_J(sums, est.layout)
    if Zu[3, 3] < 0 and not auto_sign and _ratio(sums, Ju, sigma) < FIT_RATIO:
        use = '--wrench-sign body' if wrench_sign < 0 else '--wrench-sign reaction'
        fit = fit.with_warning(
            'sign',
            f"{head}; with the wrench's sign flipped it fits: the sensor reports the "
            f'{"load on the body" if wrench_sign < 0 else "reaction"} (use {use} or auto / '
            f'wrench_sign: {-int(wrench_sign)})',
        )
    if not est.settings.lag and est.sums.a > 0:
        lagged = solve_with_lag(
            est.sums, None, None, layout=est.layout, settings=est.settings.solver,
            max_lag=est.settings.max_lag,
        )  # fmt: skip
        shifted = est.sums.shifted(lagged.lag)
        r = _ratio(shifted, shifted.J_parts(lagged.result.Z), sigma)
        # first order in the lag (M50): a large offset is not removed, only much reduced
        if r < FIT_RATIO or (r < ratio / 4 and abs(lagged.lag) > 1e-3):
            fit = fit.with_warning(
                'clock',
                f'{head}; with the wrench stamps {1e3 * lagged.lag:.1f} ms late it fits '
                f'{"" if r < FIT_RATIO else "far better "}({r:.1f}x): use --time-offset auto '
                '(node: time_offset: auto)',
            )
    suspect = _gravity_suspect(
        head, np.asarray(gravity, dtype=np.float64), measured_gravity,
        auto_sign=auto_sign, reversed_=sign_reversed,
    )  # fmt: skip
    if suspect is not None and not fit.causes:
        fit = fit.with_warning('gravity', suspect)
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


# ------------------------------------------------------------------ contacts and changes
#: A suspect run begins above this z (5 σ RMS over the six components) ...
Z_ON = 25.0
#: ... and ends after QUIET s below this
Z_OFF = 4.0
QUIET = 0.1
#: Runs shorter than this [s] go back into the sums (an excursion, not a contact)
BLIP = 0.05
#: Samples this long [s] before a run's start are held out with it (its filtered onset)
MARGIN = 0.15
#: Clean samples [s] (a filter span past the start) before a payload change is tested
CLEAN = 0.1
#: A run longer than this [s] that no body explains ends the screening (the model fails)
MAX_RUN = 10.0


@dataclass
class Screened:
    """What :meth:`ResidualMonitor.screen` decided for a batch: ``accept``, the samples for
    the sums now (in order); ``contact``: samples found to be a contact (held out);
    ``change``: the stamp [ns] where the payload changed (None: no change) with ``after``,
    the clean samples of the new payload (the new sums start with them) and
    ``transition``: samples whose filter window straddles the change (dropped);
    ``gave_up``: a run that no body explains outlasted ``MAX_RUN``."""

    accept: Samples
    contact: int = 0
    change: int | None = None
    after: Samples | None = None
    transition: int = 0
    gave_up: bool = False


def _cat(parts: list[Samples]) -> Samples:
    """The samples of the parts, in order (empty parts left out)."""
    parts = [p for p in parts if len(p)]
    return concat(parts) if parts else Samples.empty()


@dataclass
class _Reference:
    Z: NDArray[np.float64]
    lag: float
    sigma: tuple[float, float]  # force, torque per axis


@dataclass
class ResidualMonitor:
    """Contacts and payload changes (module docstring): samples in, the samples for the
    sums out, with a delay of ``MARGIN`` s (the held samples are released by
    :meth:`release` at the end of a stream). ``detect_change``: test runs for a payload
    change; ``span`` [s]: the low-pass filter's length (set by the pipeline)."""

    detect_change: bool = True
    span: float = 0.0
    _ref: _Reference | None = None
    _held: list[Samples] = field(default_factory=list)  # screened, below threshold
    _run: list[Samples] = field(default_factory=list)  # the suspect run's samples
    _run_start: int | None = None
    _quiet_since: int | None = None
    _tested_until: int = 0

    @property
    def active(self) -> bool:
        return self._ref is not None

    @property
    def in_run(self) -> bool:
        return self._run_start is not None

    def set_reference(
        self, Z: NDArray[np.float64] | None, lag: float, sigma: tuple[float, float] | None
    ) -> None:
        """The estimate the residuals are taken at (None: no screening: it does not fit or
        is not identified)."""
        if Z is None or sigma is None:
            self._ref = None
        else:
            self._ref = _Reference(Z.copy(), lag, sigma)

    def z(self, s: Samples) -> NDArray[np.float64]:
        """The normalised residual z (n,) of samples at the reference."""
        ref = self._ref
        assert ref is not None
        M, F = sample_residuals(s.Psi, s.Gamma, ref.Z, s.dGamma, ref.lag)
        sF, sM = ref.sigma
        return (np.sum(F**2, axis=1) / sF**2 + np.sum(M**2, axis=1) / sM**2) / 6.0

    def negate(self) -> None:
        """The sums' sign flipped (the sensor found to report the reaction): the held
        samples follow; the reference is dropped."""

        def flip(p: Samples) -> Samples:
            return Samples(p.Psi, -p.Gamma, p.weights, p.stamps, -p.dGamma)

        # a run screened at the other sign was no contact: back with the held samples
        self._held = [flip(p) for p in [*self._held, *self._run]]
        self._run, self._run_start, self._quiet_since = [], None, None
        self._ref = None

    def release(self) -> Samples:
        """End of a stream: the held samples, for the sums (a run in progress is ended
        first by :meth:`end_run`: its samples are dropped as a contact)."""
        out, self._held = _cat(self._held), []
        return out

    def end_run(self) -> int:
        """End a suspect run now (end of a stream, a reset); the samples it held (dropped)."""
        n = sum(len(p) for p in self._run)
        self._run, self._run_start, self._quiet_since = [], None, None
        return n

    def screen(self, s: Samples) -> Screened:
        """Screen new samples (module docstring)."""
        if self._ref is None and not self.in_run:
            held = _cat([*self._held, s])
            self._held = []
            return Screened(held)
        out = Screened(Samples.empty())
        accept: list[Samples] = []
        if not len(s):
            return out
        z = self.z(s) if self._ref is not None else np.full(len(s), np.inf)
        ns = s.stamps
        margin = int(MARGIN * 1e9)
        i = 0
        n = len(s)
        while i < n:
            if not self.in_run:
                above = np.flatnonzero(z[i:] > Z_ON)
                if not above.size:
                    self._held.append(s[i:n])
                    i = n
                    break
                j = i + int(above[0])
                self._held.append(s[i:j])
                start = int(ns[j])
                self._run_start, self._quiet_since, self._tested_until = start, None, start
                # the held samples within MARGIN of the start join the run
                held = _cat(self._held)
                keep = held.stamps < start - margin
                self._held = [held[keep]]
                self._run = [held[~keep]]
                i = j
                continue
            # in a run: find where it ends (QUIET s below Z_OFF)
            assert self._run_start is not None
            k = i
            ended_at = None
            while k < n:
                if z[k] < Z_OFF:
                    if self._quiet_since is None:
                        self._quiet_since = int(ns[k])
                    elif ns[k] - self._quiet_since >= QUIET * 1e9:
                        ended_at = k + 1
                        break
                else:
                    self._quiet_since = None
                k += 1
            stop = ended_at if ended_at is not None else n
            self._run.append(s[i:stop])
            i = stop
            run = _cat(self._run)
            length = (int(run.stamps[-1]) - self._run_start) * 1e-9 if len(run) else 0.0
            if ended_at is not None:
                self._run, self._run_start, self._quiet_since = [], None, None
                if length < BLIP + QUIET:
                    self._held.append(run)  # an excursion: back into the sums
                else:
                    out.contact += len(run)
                continue
            change = self._test_change(run) if self.detect_change else None
            if change is not None:
                clean = run.stamps >= self._run_start + int(self.span * 1e9)
                out.change = self._run_start
                out.after = run[clean]
                out.transition = int(np.count_nonzero(~clean))
                # before the change: to the old sums; the rest waits for the new estimate
                out.accept = _cat([*accept, *self._held])
                self._held = [s[i:n]]
                self._run, self._run_start, self._quiet_since = [], None, None
                self._ref = None
                return out
            if length > MAX_RUN:
                out.gave_up = True
                out.contact += len(run)
                self._run, self._run_start, self._quiet_since = [], None, None
                self._ref = None
        # what lies MARGIN before the newest sample (or the run's start) goes to the sums
        held = _cat(self._held)
        if len(held):
            limit = int(ns[-1]) - margin
            ready = held.stamps < limit
            accept.append(held[ready])
            self._held = [held[~ready]]
        out.accept = _cat([out.accept, *accept])
        return out

    def _test_change(self, run: Samples) -> NDArray | None:
        """Whether a rigid body (the bias kept) explains the run's clean samples where the
        reference does not; tested every ``CLEAN`` s of new clean samples."""
        ref = self._ref
        start = self._run_start
        if ref is None or start is None:
            return None
        clean = run.stamps >= start + int(self.span * 1e9)
        if not np.any(clean):
            return None
        newest = int(run.stamps[clean][-1])
        first = int(run.stamps[clean][0])
        if newest - first < CLEAN * 1e9 or newest - self._tested_until < CLEAN * 1e9:
            return None
        self._tested_until = newest
        part = run[clean]
        K = 0.5 * (ref.Z - ref.Z.T)
        G = part.Gamma + ref.lag * part.dGamma - K  # the bias kept as it was
        sums = FayetSums()
        sums.add(part.Psi, G, part.weights)
        Z = least_squares(sums, INERTIAL)
        if not Z[3, 3] > 0:
            return None
        r = _ratio(sums, sums.J_parts(Z), ref.sigma)
        return Z if r < FIT_RATIO else None
