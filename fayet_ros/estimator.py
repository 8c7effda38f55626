"""Least-squares identification of the Fayet matrix H by conjugate gradients (seed, sections 3-4).

Symbols (body form, see :mod:`fayet_ros.fayet`; ``<A, B> = tr(A B^T)``, the seed's scalar
product, which is ``tr(A B)`` on symmetric matrices):

- ``Psi_k``, ``Gamma_k``  (4, 4) kinematics and wrench of sample k, ``w_k`` its time weight [s]
- ``A(H) = Psi H - H Psi^T``, the model wrench of a sample
- ``J(H) = 1/4 ∫ ||A(H) - Gamma||^2 dt`` — the seed's functional, here
  ``J(H) = 1/2 <H, L(H)> - <B, H> + c``, with the running sums

    ``P = ∫ Psi^T Psi dt``                       (4, 4)
    ``Q[i, j, k, l] = ∫ Psi_ij Psi_kl dt``       (4, 4, 4, 4)   [stored as (16, 16)]
    ``B = 1/2 ∫ (Psi^T Gamma - Gamma Psi) dt``   (4, 4)  symmetric, ``= sym(X)``,
    ``X = ∫ Psi^T Gamma dt``
    ``c = 1/4 ∫ ||Gamma||^2 dt``                 scalar

- ``L(H) = 1/2 ∫ (Psi^T Psi H + H Psi^T Psi - Psi H Psi - Psi^T H Psi^T) dt``
  ``     = 1/2 (P H + H P - S - S^T)``, ``S_il = Σ_jk Q[i, j, k, l] H_jk`` — the seed's map L
- ``grad J(H) = L(H) - B``: the seed's gradient in section 3 with its right-hand term as it must
  be for a symmetric gradient (the printed ``Omega^T Gamma Theta + Theta^T Gamma Omega`` is
  antisymmetric; ``1/2 (Omega^T Gamma Theta - Theta^T Gamma Omega)`` = ``B`` above is the
  derivative of J).

The sums are additive: the sums of two disjoint sets of samples add up to the sums of their
union (:meth:`FayetSums.merge`), and memory is O(1) in recording length. ``L`` acts on the
10-dimensional space of symmetric 4x4 matrices, where it is the normal matrix ``N`` of the
problem in the coordinates ``vech(H)`` (:meth:`FayetSums.normal_equations`).

Numpy only: this module is part of the ROS-free core.
"""

from __future__ import annotations

from collections.abc import Callable
import contextlib
from dataclasses import dataclass, field
import os
import tempfile

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.fayet import unvech
from fayet_ros.inertia import InertialParameters

__all__ = [
    'FayetSums',
    'CGResult',
    'SolverSettings',
    'conjugate_gradient',
    'solve_symmetric',
    'direct_solve',
    'EstimatorSettings',
    'Estimator',
]

_BASIS = unvech(np.eye(10))  # (10, 4, 4): symmetric matrices E_a with vech(E_a) = e_a


def _inner(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    # <A, B> = tr(A B^T)
    return float(np.tensordot(A, B, axes=2))


@dataclass
class FayetSums:
    """Running sums of the integrals in L, in the gradient and in J (see the module docstring).

    ``X = ∫ Psi^T Gamma dt`` is kept whole (``B = sym(X)``), and ``c`` split into its torque
    and force parts, so that the sums of the force-weighted problem follow from these
    (:meth:`weighted`).
    """

    P: NDArray[np.float64] = field(default_factory=lambda: np.zeros((4, 4)))
    Q: NDArray[np.float64] = field(default_factory=lambda: np.zeros((16, 16)))
    X: NDArray[np.float64] = field(default_factory=lambda: np.zeros((4, 4)))
    c_torque: float = 0.0
    c_force: float = 0.0
    duration: float = 0.0
    count: int = 0

    @property
    def B(self) -> NDArray[np.float64]:
        """``B = 1/2 ∫ (Psi^T Gamma - Gamma Psi) dt = sym(X)`` (Gamma is antisymmetric)."""
        return 0.5 * (self.X + self.X.T)

    @property
    def c(self) -> float:
        """``c = 1/4 ∫ ||Gamma||^2 dt = 1/2 ∫ (|M|^2 + |F|^2) dt``."""
        return self.c_torque + self.c_force

    def add(self, Psi: ArrayLike, Gamma: ArrayLike, weights: ArrayLike) -> None:
        """Add samples: ``Psi, Gamma`` (n, 4, 4), ``weights`` (n,) integration weights [s]."""
        Psi = np.asarray(Psi, dtype=np.float64)
        Gamma = np.asarray(Gamma, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        n = w.shape[0]
        if Psi.shape != (n, 4, 4) or Gamma.shape != (n, 4, 4) or w.shape != (n,):
            raise ValueError(
                'Expected `Psi`, `Gamma` of shape (n, 4, 4) and `weights` of shape (n,), '
                f'got {Psi.shape}, {Gamma.shape}, {w.shape}.'
            )
        if n == 0:
            return
        # Rows (n, k) stacked: Σ_n Σ_k X[n, k, i] Y[n, k, j] is one (4n, 4)^T (4n, 4) product
        wPsi = (Psi * w[:, None, None]).reshape(4 * n, 4)
        rows, G = Psi.reshape(4 * n, 4), Gamma.reshape(4 * n, 4)
        # P += ∫ Psi^T Psi dt
        self.P += wPsi.T @ rows
        # Q += ∫ vec(Psi) vec(Psi)^T dt  (einsum, not BLAS: a threaded OpenBLAS gemm of this
        # shape costs 0.2 s on a 2-core machine, einsum 1 ms)
        self.Q += np.einsum('ni,nj->ij', wPsi.reshape(n, 16), Psi.reshape(n, 16))
        # X += ∫ Psi^T Gamma dt
        self.X += wPsi.T @ G
        # c += 1/4 ∫ ||Gamma||^2 dt, torque block (2 |M|^2) and force column (2 |F|^2) apart
        self.c_torque += 0.25 * float(w @ np.square(Gamma[:, :3, :3]).sum(axis=(1, 2)))
        self.c_force += 0.5 * float(w @ np.square(Gamma[:, :3, 3]).sum(axis=1))
        self.duration += float(w.sum())
        self.count += n

    def _with(self, P, Q, X, c_torque, c_force, duration) -> FayetSums:
        return FayetSums(P, Q, X, c_torque, c_force, duration, self.count)

    def merge(self, other: FayetSums) -> FayetSums:
        """Sums of the union of two disjoint sample sets."""
        merged = self._with(
            self.P + other.P,
            self.Q + other.Q,
            self.X + other.X,
            self.c_torque + other.c_torque,
            self.c_force + other.c_force,
            self.duration + other.duration,
        )
        merged.count = self.count + other.count
        return merged

    def scaled(self, factor: float) -> FayetSums:
        """All integrals times ``factor`` (exponential forgetting); the count is kept."""
        f = float(factor)
        return self._with(
            self.P * f,
            self.Q * f,
            self.X * f,
            self.c_torque * f,
            self.c_force * f,
            self.duration * f,
        )

    def copy(self) -> FayetSums:
        return self.scaled(1.0)

    def weighted(self, force_weight: float) -> FayetSums:
        """Sums of the problem with the force residual weighted by ``s = force_weight``.

        ``J_s(H) = 1/4 ∫ ||S (A(H) - Gamma) S||^2`` with ``S = diag(1, 1, 1, s)`` weighs the
        torque residual 1 and the force residual ``s^2``; it is the seed's J of
        ``Psi' = S Psi S^-1``, ``Gamma' = S Gamma S`` for ``H' = S H S`` (a change of the
        length unit: s in 1/m; the seed's J is s = 1). Its sums follow from these: the last
        row of Psi is zero, so ``P' = S^-1 P S^-1``, ``Q'_ijkl = Q_ijkl s_i s_k / (s_j s_l)``,
        ``X' = S^-1 X S``, ``c' = c_torque + s^2 c_force``.
        """
        s = float(force_weight)
        d = np.array([1.0, 1.0, 1.0, s])
        f = (d[:, None] / d[None, :]).reshape(16)
        Si = np.diag(1.0 / d)
        return self._with(
            Si @ self.P @ Si,
            self.Q * np.outer(f, f),
            Si @ self.X @ np.diag(d),
            self.c_torque,
            s * s * self.c_force,
            self.duration,
        )

    def L(self, H: ArrayLike) -> NDArray[np.float64]:
        """The seed's linear map ``L(H) = 1/2 (P H + H P - S - S^T)``."""
        H = np.asarray(H, dtype=np.float64)
        S = np.einsum('ijkl,jk->il', self.Q.reshape(4, 4, 4, 4), H)
        PH = self.P @ H
        return 0.5 * (PH + PH.T - S - S.T)

    def gradient(self, H: ArrayLike) -> NDArray[np.float64]:
        """``grad J(H) = L(H) - B`` (symmetric)."""
        return self.L(H) - self.B

    def J(self, H: ArrayLike) -> float:
        """``J(H) = 1/2 <H, L(H)> - <B, H> + c``; never below 0 up to rounding."""
        H = np.asarray(H, dtype=np.float64)
        return 0.5 * _inner(H, self.L(H)) - _inner(self.B, H) + self.c

    def J_parts(self, H: ArrayLike) -> tuple[float, float]:
        """``(J_torque, J_force)``: the torque and force parts of J(H) (J is their sum)."""
        H = np.asarray(H, dtype=np.float64)
        S2 = np.diag([1.0, 1.0, 1.0, 2.0])
        J1 = self.J(H)
        J2 = self.weighted(2.0).J(S2 @ H @ S2)  # = J_torque + 4 J_force
        J_force = (J2 - J1) / 3.0
        return J1 - J_force, J_force

    def normal_equations(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(N, b)``: ``J(H) = 1/2 x^T N x - b^T x + c`` for ``x = vech(H)``; (10, 10), (10,)."""
        # L of the ten basis matrices at once
        S = np.einsum('ijkl,bjk->bil', self.Q.reshape(4, 4, 4, 4), _BASIS)
        PE = self.P @ _BASIS
        LE = 0.5 * (PE + np.swapaxes(PE, 1, 2) - S - np.swapaxes(S, 1, 2))  # (10, 4, 4)
        N = np.einsum('aij,bij->ab', _BASIS, LE)
        b = np.einsum('aij,ij->a', _BASIS, self.B)
        return 0.5 * (N + N.T), b

    _SHAPES = {
        'P': (4, 4),
        'Q': (16, 16),
        'X': (4, 4),
        'c_torque': (),
        'c_force': (),
        'duration': (),
        'count': (),
    }

    def to_arrays(self) -> dict[str, NDArray[np.float64]]:
        """Plain arrays for persistence (``numpy.savez``)."""
        return {key: np.array(getattr(self, key)) for key in self._SHAPES}

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> FayetSums:
        """Inverse of :meth:`to_arrays`; checks keys, shapes and finiteness."""
        for key, shape in cls._SHAPES.items():
            if key not in arrays:
                raise ValueError(f'Expected array `{key}` in the sums, got keys {sorted(arrays)}.')
            value = np.asarray(arrays[key])
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f'Expected `{key}` finite with shape {shape}, got {value.shape}.')
        return cls(
            np.array(arrays['P'], dtype=np.float64),
            np.array(arrays['Q'], dtype=np.float64),
            np.array(arrays['X'], dtype=np.float64),
            float(arrays['c_torque']),
            float(arrays['c_force']),
            float(arrays['duration']),
            int(arrays['count']),
        )


@dataclass(frozen=True)
class SolverSettings:
    """Stopping rule of the conjugate gradients: ``|G| <= rtol |B| + atol`` or ``max_iterations``.

    ``restart``: the search direction is reset to ``-G`` every ``restart`` iterations (the
    dimension of the space of symmetric 4x4 matrices, after which CG has converged in exact
    arithmetic).
    """

    rtol: float = 1e-9
    atol: float = 0.0
    max_iterations: int = 60
    restart: int = 10

    def __post_init__(self) -> None:
        if not (self.rtol >= 0 and self.atol >= 0 and self.rtol + self.atol > 0):
            raise ValueError(
                f'Expected rtol, atol >= 0 and not both 0, got {self.rtol}, {self.atol}.'
            )
        if self.max_iterations < 1 or self.restart < 1:
            raise ValueError(
                'Expected max_iterations, restart >= 1, '
                f'got {self.max_iterations}, {self.restart}.'
            )


@dataclass(frozen=True)
class CGResult:
    """Outcome of :func:`conjugate_gradient`."""

    H: NDArray[np.float64]
    iterations: int
    gradient_norm: float
    converged: bool


def conjugate_gradient(
    sums: FayetSums,
    H0: ArrayLike | None = None,
    *,
    settings: SolverSettings = SolverSettings(),
) -> CGResult:
    """Minimise J over symmetric 4x4 matrices: the seed's steps 0-3, warm-started from ``H0``.

    ``H0 = None`` is a cold start from the zero matrix.
    """
    return solve_symmetric(sums.L, sums.B, H0, settings=settings)


def solve_symmetric(
    L: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    B: NDArray[np.float64],
    H0: ArrayLike | None = None,
    *,
    settings: SolverSettings = SolverSettings(),
) -> CGResult:
    """The seed's conjugate gradients for ``min 1/2 <H, L(H)> - <B, H>`` over symmetric 4x4
    matrices, for any self-adjoint positive map ``L`` (the seed's, or the Newton system of
    the constrained solve in :mod:`fayet_ros.consistency`)."""
    H = np.zeros((4, 4)) if H0 is None else np.array(H0, dtype=np.float64)
    if H.shape != (4, 4) or not np.all(np.isfinite(H)):
        raise ValueError(f'Expected a finite (4, 4) initial H0, got shape {H.shape}.')
    H = 0.5 * (H + H.T)
    eps = settings.rtol * np.sqrt(_inner(B, B)) + settings.atol
    # Step 0: G_0 = grad J(H_0) = L(H_0) - B, D_0 = -G_0
    G = L(H) - B
    gg = _inner(G, G)
    D = -G
    p = 0
    while np.sqrt(gg) > eps and p < settings.max_iterations:
        # Step 1: mu_p = -<G_p, D_p> / <D_p, L(D_p)>  (exact line search, seed remark 1)
        LD = L(D)
        curvature = _inner(D, LD)
        if not curvature > 0.0:
            break  # direction of zero curvature: the data do not determine H along D
        mu = -_inner(G, D) / curvature
        # Step 2: H_{p+1} = H_p + mu_p D_p, G_{p+1} = grad J(H_{p+1})
        H = H + mu * D
        G_next = L(H) - B
        gg_next = _inner(G_next, G_next)
        p += 1
        # Step 3: gamma_p = <G_{p+1}, G_{p+1} - G_p> / <G_p, G_p>, D_{p+1} = -G_{p+1} + gamma_p D_p
        if p % settings.restart == 0:
            D = -G_next
        else:
            gamma_p = max(_inner(G_next, G_next - G) / gg, 0.0)
            D = -G_next + gamma_p * D
        G, gg = G_next, gg_next
    return CGResult(H, p, float(np.sqrt(gg)), bool(np.sqrt(gg) <= eps))


def direct_solve(sums: FayetSums) -> NDArray[np.float64]:
    """H from the normal equations ``N vech(H) = b`` by a dense solve. Test oracle only."""
    N, b = sums.normal_equations()
    return unvech(np.linalg.solve(N, b))


@dataclass(frozen=True)
class EstimatorSettings:
    """How the estimate is made from the sums.

    - ``solver``: CG stopping rule
    - ``half_life`` [s of data]: exponential forgetting of old data for slowly changing
      payloads (0 = off, every sample counts the same)
    - ``force_weight`` [1/m]: weight of the force residual against the torque residual
      (:meth:`FayetSums.weighted`); 1 is the seed's J; None (default) estimates it from the
      residuals as ``σ_torque / σ_force``, the weighting of least variance
    - ``consistent``: constrain the estimate to H ≻ 0 (:mod:`fayet_ros.consistency`)
    - ``block`` [s of data]: block length of the uncertainty estimate
      (:mod:`fayet_ros.uncertainty`); longer than the filter's window
    """

    solver: SolverSettings = SolverSettings()
    half_life: float = 0.0
    force_weight: float | None = None
    consistent: bool = True
    block: float = 1.0

    def __post_init__(self) -> None:
        if not (self.half_life >= 0 and np.isfinite(self.half_life)):
            raise ValueError(f'Expected half_life >= 0 s, got {self.half_life}.')
        if self.force_weight is not None and not (
            np.isfinite(self.force_weight) and self.force_weight > 0
        ):
            raise ValueError(f'Expected force_weight > 0 or None, got {self.force_weight}.')
        if not (self.block > 0 and np.isfinite(self.block)):
            raise ValueError(f'Expected block > 0 s, got {self.block}.')


class Estimator:
    """Running sums plus the current estimate, re-solved by warm-started CG.

    State in the open: ``sums`` (:class:`FayetSums`), ``scores`` (for the uncertainty),
    ``H`` (the current estimate, None before the first solve), ``result`` (the last
    :class:`CGResult`, of the unconstrained problem), ``constrained`` (the last
    :class:`fayet_ros.consistency.ConstrainedResult`), ``force_weight`` (in use); changed
    only by :meth:`update`, :meth:`solve` and :meth:`reset`.
    """

    def __init__(self, settings: EstimatorSettings = EstimatorSettings()) -> None:
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Forget all data and the estimate (e.g. a new payload)."""
        from fayet_ros.uncertainty import ScoreSums

        self.sums = FayetSums()
        self.scores = ScoreSums()
        self._block = FayetSums()
        self.H: NDArray[np.float64] | None = None
        self.result: CGResult | None = None
        self.constrained = None
        fw = self.settings.force_weight
        self.force_weight = 1.0 if fw is None else float(fw)

    def update(self, Psi: ArrayLike, Gamma: ArrayLike, weights: ArrayLike) -> None:
        """Add samples (see :meth:`FayetSums.add`), forgetting old data first if configured."""
        Psi = np.asarray(Psi, dtype=np.float64)
        Gamma = np.asarray(Gamma, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        if self.settings.half_life > 0 and w.size:
            # old integrals decay by 2^(-Δ/half_life) over the Δ seconds of new data
            f = 0.5 ** (float(w.sum()) / self.settings.half_life)
            self.sums = self.sums.scaled(f)
            self.scores = self.scores.scaled(f)
            self._block = self._block.scaled(f)
        self.sums.add(Psi, Gamma, w)
        # the same samples, cut into blocks of `block` seconds, for the uncertainty
        start = 0
        while start < w.size:
            room = self.settings.block - self._block.duration
            cum = np.cumsum(w[start:])
            n = int(np.searchsorted(cum, room - 1e-12, 'left')) + 1
            stop = min(start + n, w.size)
            self._block.add(Psi[start:stop], Gamma[start:stop], w[start:stop])
            start = stop
            if self._block.duration >= self.settings.block - 1e-12:
                self._close_block()

    def _close_block(self) -> None:
        self.scores.close_block(self._block)
        self._block = FayetSums()

    def solve(self) -> CGResult:
        """Re-solve H by CG, warm-started from the current estimate; then, if configured,
        re-estimate the force weight from the residuals (re-solving while it moves by more
        than 10 %, at most 3 times) and enforce H ≻ 0."""
        for _ in range(3):
            s = self.force_weight
            result = self._solve_weighted(s)
            if self.settings.force_weight is not None:
                break
            self._update_force_weight()
            if abs(np.log(self.force_weight / s)) < 0.1:
                break
        return result

    def _solve_weighted(self, s: float) -> CGResult:
        from fayet_ros.consistency import consistent_solve

        S, Si = np.diag([1.0, 1.0, 1.0, s]), np.diag([1.0, 1.0, 1.0, 1.0 / s])
        sw = self.sums if s == 1.0 else self.sums.weighted(s)
        H0 = None if self.H is None else S @ self.H @ S
        res = conjugate_gradient(sw, H0, settings=self.settings.solver)
        H = Si @ res.H @ Si
        self.result = CGResult(H, res.iterations, res.gradient_norm, res.converged)
        if self.settings.consistent:
            self.constrained = consistent_solve(
                sw, H0, settings=self.settings.solver, unconstrained=res.H
            )
            H = Si @ self.constrained.H @ Si
        self.H = 0.5 * (H + H.T)
        return self.result

    def _update_force_weight(self) -> None:
        # σ_torque / σ_force from the residual split of J at the estimate (3 components each)
        J_t, J_f = self.sums.J_parts(self.H)
        if J_t > 1e-15 * self.sums.c and J_f > 1e-15 * self.sums.c:
            self.force_weight = float(np.clip(np.sqrt(J_t / J_f), 1e-4, 1e4))

    def uncertainty(self):
        """:class:`fayet_ros.uncertainty.Uncertainty` of the current estimate (None before
        a solve)."""
        from fayet_ros.uncertainty import uncertainty

        if self.H is None or not self.H[3, 3] > 0:
            return None
        return uncertainty(self.sums, self.scores, self.H, force_weight=self.force_weight)

    # ------------------------------------------------------------------ persistence
    STATE_FORMAT = 1

    def save(self, path: str | os.PathLike[str], **meta: str) -> None:
        """Write the running sums and the estimate to ``path`` atomically: a temporary file
        in the same folder, flushed to disk, then renamed over ``path`` (a reader sees the
        old file or the new one, never half of one). ``meta``: strings stored beside (e.g.
        the settings the sums were made with)."""
        path = os.fspath(path)
        arrays = {
            **self.sums.to_arrays(),
            **self.scores.to_arrays(),
            # the block being filled, so that no data is lost for the uncertainty either
            **{f'block_{k}': v for k, v in self._block.to_arrays().items()},
            'format': np.array(self.STATE_FORMAT),
            'force_weight': np.array(self.force_weight),
            'H': np.full((4, 4), np.nan) if self.H is None else self.H,
        }
        arrays.update({f'meta_{k}': np.array(str(v)) for k, v in meta.items()})
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(prefix='.fayet_state_', suffix='.npz', dir=folder)
        try:
            with os.fdopen(fd, 'wb') as f:
                np.savez(f, **arrays)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def load(self, path: str | os.PathLike[str], **meta: str) -> None:
        """Restore what :meth:`save` wrote. Raises ``ValueError`` (with the reason) for a
        missing, corrupt or incompatible file, or one saved with other ``meta``; the
        estimator is then left as it was."""
        from fayet_ros.uncertainty import ScoreSums

        try:
            with np.load(os.fspath(path), allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except FileNotFoundError:
            raise ValueError(f'no state file {os.fspath(path)!r}') from None
        except Exception as err:  # zipfile.BadZipFile, EOFError, OSError, ValueError ...
            raise ValueError(f'state file {os.fspath(path)!r} is not readable: {err}') from err
        if int(arrays.get('format', -1)) != self.STATE_FORMAT:
            raise ValueError(
                f'state file format {arrays.get("format")!r}, expected {self.STATE_FORMAT}'
            )
        for k, v in meta.items():
            got = str(arrays.get(f'meta_{k}', ''))
            if got != str(v):
                raise ValueError(f'state file was made with {k}={got!r}, not {v!r}')
        try:
            sums = FayetSums.from_arrays(arrays)
            scores = ScoreSums.from_arrays(arrays)
            block = FayetSums.from_arrays(
                {k[6:]: v for k, v in arrays.items() if k.startswith('block_')}
            )
            H = np.asarray(arrays['H'], dtype=np.float64)
            fw = float(arrays['force_weight'])
        except KeyError as err:
            raise ValueError(f'state file lacks {err}') from None
        if H.shape != (4, 4) or not (np.isfinite(fw) and fw > 0):
            raise ValueError('state file holds an invalid estimate or force weight')
        self.sums, self.scores, self._block = sums, scores, block
        self.H = None if not np.all(np.isfinite(H)) else H
        self.force_weight = fw if self.settings.force_weight is None else self.force_weight
        self.result = self.constrained = None

    def merge(self, other: Estimator) -> Estimator:
        """An estimator holding the data of both (its estimate is not solved yet)."""
        merged = Estimator(self.settings)
        merged.sums = self.sums.merge(other.sums)
        merged.H = self.H
        merged.force_weight = self.force_weight
        return merged

    @property
    def parameters(self) -> InertialParameters | None:
        """(m, c, I_G) of the current H, or None before a solve or if the mass is not > 0."""
        if self.H is None or not self.H[3, 3] > 0:
            return None
        return InertialParameters.from_pseudo_inertia(self.H)

    @property
    def residual_rms(self) -> float:
        """RMS of the six wrench components' residual at the current H [N, N m mixed]."""
        if self.H is None or self.sums.duration <= 0:
            return float('nan')
        # J = 1/4 ∫ ||A - Gamma||^2 = 1/2 ∫ |residual wrench|^2 dt
        return float(np.sqrt(max(2.0 * self.sums.J(self.H), 0.0) / (6.0 * self.sums.duration)))
