"""The compensated wrench of ``~/contact_wrench`` (``contact_filter: causal``): one per input
wrench, as it comes.

contact = recorded − bias − model, in the recorded stream's axes and sign (docs/method.md
§3.16), where the model is the current estimate's wrench ``Psi H - H Psi^T``
(:func:`fayet_ros.core.fit.model_wrench`) at the wrench's stamp (on the pose clock: the
stamp plus the estimate's ``time_offset``), from the poses received so far:

- the static part, ``-R^T gravity``, from the newest pose at or before that stamp, turned on
  to the stamp by its angular velocity (no filter, no delay);
- the dynamic part, ``R^T R_dd`` and ``R^T T_dd``, from a causal local fit: the
  least-squares quartic through the poses of the last ``max(2 delay, MIN_WINDOW)`` seconds (at
  their own stamps), evaluated ``delay`` before the newest pose. A longer fit averages out
  more pose noise; a longer delay predicts less and lags the accelerations more.

A pose's kinematics are computed once when it comes, from it and the poses before it: what a
wrench gets never changes with later poses. A wrench without a pose at most ``max_gap``
before it, or whose fit spans a dropout, gets none (nan).

Numpy only (no ROS): the node feeds it the arrays it decoded.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.fayet import unskew, wrench_from_gamma
from fayet_ros.core.fit import model_wrench
from fayet_ros.core.rotations import quaternion_to_matrix
from fayet_ros.core.stamps import NS
from fayet_ros.preprocess.stages.validate import MIN_QUATERNION_NORM

__all__ = ['CONTACT_FILTERS', 'ContactCompensator', 'fit_weights']

#: How ``~/contact_wrench`` is computed: ``causal`` (this module, one per input wrench, in its
#: callback) or ``smoothed`` (the filtered samples' residual, a filter delay later:
#: :meth:`fayet_ros.pipeline.screen.Screening.contact_wrench`)
CONTACT_FILTERS = ('causal', 'smoothed')

_DEGREE = 4  # of the local fit
#: The shortest span [s] of poses a fit takes (longer ones: twice the delay, centred); on
#: bench/bench_contact.py's recordings shorter fits carry more pose noise than they save lag
MIN_WINDOW = 0.12
_INTERVALS = 32  # poses whose median interval sets the fit's length
_SPAN_TOLERANCE = 1.5  # a fit spanning more than this times its nominal length has a dropout
_KEEP = 1.0  # s of poses kept behind the newest (wrenches arrive later than poses)
_JUMP = 1.0  # s: a pose stamp this far behind the newest starts the poses over (a new epoch)
# the columns of a pose's row: position, R (row-major), -R^T gravity, the body angular
# velocity, the delayed dynamic part (rows 0-2 of [[R^T R_dd, R^T T_dd], [0, 0]], row-major),
# its wrench under the current estimate (torque, force), and the first and second time
# derivatives of -R^T gravity at constant omega
_P, _R, _UP, _W, _D, _M, _U1, _U2 = (
    slice(a, a + n) for a, n in zip(
        (0, 3, 12, 15, 18, 30, 36, 39), (3, 9, 3, 3, 12, 6, 3, 3), strict=True
    )
)  # fmt: skip
_COLUMNS = 42
_GRAVITY_ROWS = [3, 7, 11]  # the dynamic part's entries that -R^T gravity adds to


def fit_weights(offsets: NDArray[np.float64], degree: int) -> NDArray[np.float64]:
    """Weights (..., 3, m) of the value, the first and the second derivative at 0 of the
    least-squares polynomial of ``degree`` through samples at ``offsets`` (..., m) [s]."""
    scale = np.abs(offsets).max(axis=-1, keepdims=True)[..., None]
    V = (offsets / scale[..., 0])[..., :, None] ** np.arange(degree + 1)  # (..., m, p + 1)
    Vt = np.swapaxes(V, -1, -2)
    P = np.linalg.solve(Vt @ V, Vt)[..., :3, :]  # coefficients of 1, u, u^2
    return P * np.array([1.0, 1.0, 2.0])[:, None] / scale ** np.arange(3)[:, None]


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise a x b of (n, 3) arrays (np.cross costs more than the arithmetic)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class ContactCompensator:
    """Poses in as they come (:meth:`add_poses`); for each wrench, the contact wrench at its
    stamp under an estimate (:meth:`contact`). ``delay`` [s]: the dynamic part's (see the
    module docstring); ``gravity`` in W; ``max_gap`` [s]: the oldest a pose may be for a
    wrench after it."""

    def __init__(self, *, delay: float, gravity: ArrayLike, max_gap: float = 0.05) -> None:
        if not (delay >= 0 and np.isfinite(delay)):
            raise ValueError(f'Expected a contact delay >= 0 s, got {delay}.')
        self.delay = float(delay)
        self.window = max(2.0 * self.delay, MIN_WINDOW)
        self.gravity = np.asarray(gravity, dtype=np.float64).reshape(3)
        self.max_gap = float(max_gap)
        self.reset()

    def reset(self) -> None:
        """Forget the poses (a new stream, a jump back in time)."""
        self._t = np.zeros(1024, np.int64)  # stamps [ns] of the rows
        self._rows = np.zeros((1024, _COLUMNS))  # one per pose (the _P ... _M columns)
        self._n = 0
        self._Z: NDArray[np.float64] | None = None  # the estimate the _M columns are under
        self._map = np.zeros((12, 6))  # the dynamic part's entries -> wrench under _Z
        self._bias = np.zeros(6)  # torque, force
        self._uniform: tuple[float, NDArray, NDArray] | None = None  # cached fit weights
        self.interval: float | None = None  # the poses' nominal interval [s], once known

    @property
    def poses(self) -> int | None:
        """Poses in a fit (None before the interval is known)."""
        if self.interval is None:
            return None
        return max(_DEGREE + 1, int(round(self.window / self.interval)) + 1)

    def add_poses(self, stamps: ArrayLike, positions: ArrayLike, quaternions: ArrayLike) -> None:
        """Poses of B in W (stamps int ns, positions (n, 3), quaternions (n, 4) x, y, z, w);
        unusable ones and those not after the newest are left out (the pipeline counts
        them)."""
        s = np.asarray(stamps, dtype=np.int64).reshape(-1)
        if not s.size:
            return
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        q = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
        n = self._n
        if n and s[0] < self._t[n - 1] - _JUMP * NS:
            self.reset()
            n = 0
        last = self._t[n - 1] if n else 0
        norm = np.sqrt(np.einsum('ij,ij->i', q, q))
        ok = (s > last) & np.isfinite(p).all(axis=1) & (norm >= MIN_QUATERNION_NORM)
        if s.size > 1:
            ok[1:] &= np.diff(s) > 0  # in order, once each (the pipeline sorts the rest)
        if not ok.all():
            s, p, q, norm = s[ok], p[ok], q[ok], norm[ok]
            if not s.size:
                return
        k = s.size
        self._room(k)
        n = self._n
        R = quaternion_to_matrix(q / norm[:, None])
        rows = self._rows[n : n + k]
        self._t[n : n + k] = s
        rows[:, _P] = p
        rows[:, _R] = R.reshape(k, 9)
        rows[:, _UP] = -(self.gravity @ R)  # -R^T g
        self._n = n + k
        if self.interval is None and self._n > _INTERVALS:
            self.interval = float(np.median(np.diff(self._t[self._n - _INTERVALS : self._n])))
            self.interval /= NS
        self._kinematics(n)
        rows[:, _M] = rows[:, _D] @ self._map

    def _room(self, k: int) -> None:
        """Room for k more rows: the stale ones dropped (older than _KEEP behind the newest,
        beyond what the next fits need), or the arrays grown."""
        n = self._n
        if n + k <= self._t.size:
            return
        m = self.poses or 0
        stale = int(np.searchsorted(self._t[:n], self._t[n - 1] - int(_KEEP * NS))) if n else 0
        cut = max(0, min(stale, n - m))
        keep = n - cut
        size = max(self._t.size, 2 * (keep + k))
        t, rows = np.zeros(size, np.int64), np.zeros((size, _COLUMNS))
        t[:keep], rows[:keep] = self._t[cut:n], self._rows[cut:n]
        self._t, self._rows, self._n = t, rows, keep

    def _weights(self, t: NDArray[np.int64]) -> tuple[NDArray, NDArray]:
        """The fit's weights at its end and at its centre ((n or 1), 3, m), for fits at
        stamps t (n, m): one solve for all on a uniform grid, one each otherwise."""
        assert self.interval is not None
        rel = (t - t[:, -1:]) / NS
        m = t.shape[1]
        grid = (np.arange(m) - (m - 1)) * self.interval
        if np.abs(rel - grid).max() <= 1e-6 * self.interval:
            if self._uniform is None or self._uniform[0] != self.interval:
                self._uniform = (
                    self.interval,
                    fit_weights(grid, _DEGREE)[None],
                    fit_weights(grid + self.delay, _DEGREE)[None],
                )
            return self._uniform[1], self._uniform[2]
        return fit_weights(rel, _DEGREE), fit_weights(rel + self.delay, _DEGREE)

    def _kinematics(self, first: int) -> None:
        """The angular velocity and the delayed dynamic part of the rows from ``first`` on
        (nan where the fit lacks poses or spans a dropout)."""
        rows = self._rows[first : self._n]
        rows[:, _W] = np.nan
        rows[:, _D] = np.nan
        m = self.poses
        if m is None or self._n < m:
            return
        ends = np.arange(max(first, m - 1), self._n)
        idx = ends[:, None] - np.arange(m - 1, -1, -1)  # (n, m): the fit's poses, in order
        t = self._t[idx]
        assert self.interval is not None
        ok = (t[:, -1] - t[:, 0]) / NS <= _SPAN_TOLERANCE * (m - 1) * self.interval
        R = self._rows[idx, _R]  # (n, m, 9)
        T = self._rows[idx, _P]
        at_end, at = self._weights(t)
        Rk = (at_end[:, 0:1] @ R).reshape(-1, 3, 3)  # the fit at the newest pose
        dRk = (at_end[:, 1:2] @ R).reshape(-1, 3, 3)
        Rct = np.swapaxes((at[:, 0:1] @ R).reshape(-1, 3, 3), 1, 2)  # at the centre
        Rdd = (at[:, 2:3] @ R).reshape(-1, 3, 3)
        Tdd = (at[:, 2:3] @ T)[:, 0]
        W = np.swapaxes(Rk, 1, 2) @ dRk  # omega_b x
        D = np.empty((ends.size, 3, 4))
        D[:, :, :3] = Rct @ Rdd
        D[:, :, 3] = (Rct @ Tdd[:, :, None])[:, :, 0]
        out = self._rows[ends]
        w = unskew(W)
        out[:, _W] = w
        # d/dt (-R^T g) = -omega x u in B; d2/dt2 = omega x (omega x u)
        out[:, _U1] = -_cross(w, out[:, _UP])
        out[:, _U2] = -_cross(w, out[:, _U1])
        out[:, _D] = D.reshape(-1, 12)
        out[~ok, _W] = np.nan
        out[~ok, _D] = np.nan
        self._rows[ends] = out

    def _under(self, Z: NDArray[np.float64]) -> None:
        """The map from the dynamic part to its wrench under ``Z``, the bias, and the rows'
        wrenches (once for each new estimate)."""
        if self._Z is not None and np.array_equal(Z, self._Z):
            return
        self._Z = np.array(Z, dtype=np.float64)
        unit = np.zeros((12, 4, 4))
        unit[:, :3, :].reshape(12, 12)[:] = np.eye(12)
        self._map = model_wrench(unit, self._Z)  # (12, 6): per entry of rows 0-2 of Psi
        M, F = wrench_from_gamma(0.5 * (self._Z - self._Z.T))
        self._bias = np.concatenate([M, F])
        rows = self._rows[: self._n]
        rows[:, _M] = rows[:, _D] @ self._map

    def contact(
        self,
        stamps: ArrayLike,
        forces: ArrayLike,
        torques: ArrayLike,
        Z: NDArray[np.float64],
        *,
        sign: float = 1.0,
        time_offset: float = 0.0,
    ) -> NDArray[np.float64]:
        """The contact wrench (n, 6: force, torque) of wrenches (stamps int ns, forces and
        torques (n, 3) in B axes, as recorded) under the estimate ``Z`` (H and the bias, in
        the sums' sign: ``sign`` times the recorded one) with ``time_offset`` [s] putting the
        wrench stamps on the pose clock (:class:`~fayet_ros.pipeline.estimate.Estimate`'s
        ``Z``, ``wrench_sign``, ``time_offset``); nan rows where there is no pose for it
        (none within ``max_gap`` before it, or its fit spans a dropout)."""
        stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
        out = np.full((stamps.size, 6), np.nan)
        if not stamps.size or not self._n:
            return out
        self._under(Z)
        on_pose_clock = stamps + int(round(time_offset * NS))
        k = np.searchsorted(self._t[: self._n], on_pose_clock, 'right') - 1
        age = (on_pose_clock - self._t[k]) / NS
        rows = self._rows[k]
        ok = (k >= 0) & (age <= self.max_gap) & np.isfinite(rows[:, _M.start])
        if not ok.all():
            rows, age = rows[ok], age[ok]
        # the newest pose's -R^T g turned on to the wrench's stamp, to second order in its age
        a = age[:, None]
        u = rows[:, _UP] + a * rows[:, _U1] + (0.5 * a * a) * rows[:, _U2]
        model = rows[:, _M] + u @ self._map[_GRAVITY_ROWS] + self._bias  # torque, force
        out[:, :3] = np.asarray(forces, dtype=np.float64).reshape(-1, 3)
        out[:, 3:] = np.asarray(torques, dtype=np.float64).reshape(-1, 3)
        # recorded = sign x (model + bias) + contact, in the recorded sign
        out[ok, :3] -= sign * model[:, 3:]
        out[ok, 3:] -= sign * model[:, :3]
        out[~ok] = np.nan
        return out
