"""Running sums of the least-squares functional J, its map L and its gradient (docs/method.md
§3.5, §3.7 and §3.12; the paper's section 3).

Symbols (body form, see :mod:`fayet_ros.core.fayet`; ``<A, B> = tr(A B^T)``):

- ``Psi_k``, ``Gamma_k``  (4, 4) kinematics and measured wrench of sample k, ``w_k`` its time
  weight [s]
- ``Z = H + K``: the unknowns (:mod:`fayet_ros.core.layout`), H symmetric (the Fayet matrix), K
  antisymmetric (the sensor bias as a wrench matrix; zero when it is not estimated)
- model of the measured wrench: ``A(H) + K`` with ``A(H) = Psi H - H Psi^T``
- ``J(Z) = 1/4 ∫ ||A(H) + K - Gamma||^2 dt`` — the paper's functional (K = 0) — is here
  ``J(Z) = 1/2 <Z, L(Z)> - <B, Z> + c`` with the running sums

    ``P = ∫ Psi^T Psi dt``                       (4, 4)
    ``Q[i, j, k, l] = ∫ Psi_ij Psi_kl dt``       (4, 4, 4, 4)   [stored as (16, 16)]
    ``X = ∫ Psi^T Gamma dt``                     (4, 4)
    ``C = ∫ Psi dt``                             (4, 4)   (couples H and K)
    ``G = ∫ Gamma dt``                           (4, 4)   antisymmetric
    ``T = ∫ dt`` (``duration``), ``c = 1/4 ∫ ||Gamma||^2 dt``

- ``L(Z)`` (M16), (M34): the H part is the paper's map plus the coupling to K, the K part the
  coupling to H plus ``T/2 K``::

    L_H = 1/2 (P H + H P - S - S^T) + 1/2 (C^T K - K C),   S_il = Σ_jk Q[i, j, k, l] H_jk
    L_K = 1/2 (C H - H C^T) + T/2 K

- ``B = sym(X) + 1/2 G``: the gradient's constant term; ``sym(X) = 1/2 ∫ (Psi^T Gamma -
  Gamma Psi) dt`` is the paper's, with its printed ``Omega^T Gamma Theta + Theta^T Gamma
  Omega`` (antisymmetric) corrected to the derivative of J (docs/method.md, section 7)
- ``grad J(Z) = L(Z) - B``, projected onto the layout's subspace

The sums are additive (:meth:`FayetSums.merge`: the sums of two disjoint sets of samples
are the sums of their union) and their memory is O(1) in the recording length.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.layout import INERTIAL, Layout

__all__ = ['FayetSums', 'SampleRows', 'inner', 'weight_matrix', 'normal_equations_of', 'rhs_of']


def inner(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    """The paper's scalar product ``<A, B> = tr(A B^T)`` (of two 4x4 matrices: the sum of
    their entrywise products; ``vdot`` flattens, cheaper than ``tensordot`` here)."""
    return float(np.vdot(A, B))


def weight_matrix(force_weight: float) -> NDArray[np.float64]:
    """``S = diag(1, 1, 1, s)`` of the force weighting (see :meth:`FayetSums.weighted`)."""
    return np.diag([1.0, 1.0, 1.0, float(force_weight)])


def _zeros4() -> NDArray[np.float64]:
    return np.zeros((4, 4))


def _sym(A: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def _skew(A: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (A - np.swapaxes(A, -1, -2))


class SampleRows:
    """Samples for :meth:`FayetSums.add_rows`, checked, with what each sample adds to the
    scalar sums computed once for all of them: ``Psi``, ``Gamma``, ``D`` (dGamma or None)
    (n, 4, 4), ``w`` (n,), ``wPsi = w Psi``; per sample ``MM = |M|^2`` summed over the
    torque block, ``FF`` over the force column, ``MD``, ``FD`` of Gamma * dGamma, ``DD_M``,
    ``DD_F`` of dGamma^2."""

    __slots__ = ('Psi', 'Gamma', 'D', 'w', 'n', 'wPsi', 'MM', 'FF', 'MD', 'FD', 'DD_M', 'DD_F')

    def __init__(
        self, Psi: ArrayLike, Gamma: ArrayLike, weights: ArrayLike, dGamma: ArrayLike | None
    ) -> None:
        Psi = np.asarray(Psi, dtype=np.float64)
        Gamma = np.asarray(Gamma, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        n = w.shape[0]
        if Psi.shape != (n, 4, 4) or Gamma.shape != (n, 4, 4) or w.shape != (n,):
            raise ValueError(
                'Expected `Psi`, `Gamma` of shape (n, 4, 4) and `weights` of shape (n,), '
                f'got {Psi.shape}, {Gamma.shape}, {w.shape}.'
            )
        D = None if dGamma is None else np.asarray(dGamma, dtype=np.float64)
        if D is not None and D.shape != Gamma.shape:
            raise ValueError(f'Expected `dGamma` of shape {Gamma.shape}, got {D.shape}.')
        self.Psi, self.Gamma, self.D, self.w, self.n = Psi, Gamma, D, w, n
        self.wPsi = Psi * w[:, None, None]
        self.MM = np.square(Gamma[:, :3, :3]).sum(axis=(1, 2))
        self.FF = np.square(Gamma[:, :3, 3]).sum(axis=1)
        if D is not None:
            self.MD = (Gamma[:, :3, :3] * D[:, :3, :3]).sum(axis=(1, 2))
            self.FD = (Gamma[:, :3, 3] * D[:, :3, 3]).sum(axis=1)
            self.DD_M = np.square(D[:, :3, :3]).sum(axis=(1, 2))
            self.DD_F = np.square(D[:, :3, 3]).sum(axis=1)


@dataclass
class FayetSums:
    """Running sums of the integrals in J, L and the gradient (see the module docstring).

    ``c`` is kept split into its torque and force parts, so that the sums of the
    force-weighted problem follow from these (:meth:`weighted`).
    """

    P: NDArray[np.float64] = field(default_factory=_zeros4)
    Q: NDArray[np.float64] = field(default_factory=lambda: np.zeros((16, 16)))
    X: NDArray[np.float64] = field(default_factory=_zeros4)
    C: NDArray[np.float64] = field(default_factory=_zeros4)
    G: NDArray[np.float64] = field(default_factory=_zeros4)
    # the clock offset's (docs/method.md §3.15): with dGamma the wrench's time derivative,
    # Xd = ∫ Psi^T dGamma dt, Gd = ∫ dGamma dt, e = 1/4 ∫ <Gamma, dGamma> dt and
    # a = 1/4 ∫ ||dGamma||^2 dt (torque and force parts apart, as c)
    Xd: NDArray[np.float64] = field(default_factory=_zeros4)
    Gd: NDArray[np.float64] = field(default_factory=_zeros4)
    c_torque: float = 0.0
    c_force: float = 0.0
    e_torque: float = 0.0
    e_force: float = 0.0
    a_torque: float = 0.0
    a_force: float = 0.0
    duration: float = 0.0
    count: int = 0

    @property
    def c(self) -> float:
        """``c = 1/4 ∫ ||Gamma||^2 dt = 1/2 ∫ (|M|^2 + |F|^2) dt``."""
        return self.c_torque + self.c_force

    def add(
        self,
        Psi: ArrayLike,
        Gamma: ArrayLike,
        weights: ArrayLike,
        dGamma: ArrayLike | None = None,
    ) -> None:
        """Add samples: ``Psi, Gamma`` (n, 4, 4), ``weights`` (n,) integration weights [s],
        ``dGamma`` (n, 4, 4) the time derivative of Gamma (None: not known, zeros)."""
        rows = SampleRows(Psi, Gamma, weights, dGamma)
        if rows.n:
            self.add_rows(rows, 0, rows.n)

    def add_rows(self, rows: SampleRows, start: int, stop: int) -> None:
        """Add the samples ``start:stop`` of ``rows`` (the same sums as :meth:`add` of
        them, bit for bit: each piece's products on its own rows)."""
        n = stop - start
        if n <= 0:
            return
        Psi, w = rows.Psi[start:stop], rows.w[start:stop]
        # Rows (n, k) stacked: Σ_n Σ_k X[n, k, i] Y[n, k, j] is one (4n, 4)^T (4n, 4) product
        wPsi = rows.wPsi[start:stop].reshape(4 * n, 4)
        Gr = rows.Gamma[start:stop].reshape(4 * n, 4)
        # P += ∫ Psi^T Psi dt
        self.P += wPsi.T @ Psi.reshape(4 * n, 4)
        # Q += ∫ vec(Psi) vec(Psi)^T dt  (BLAS on one thread: fayet_ros.console)
        self.Q += wPsi.reshape(n, 16).T @ Psi.reshape(n, 16)
        # X += ∫ Psi^T Gamma dt
        self.X += wPsi.T @ Gr
        # C += ∫ Psi dt, G += ∫ Gamma dt (the product tensordot makes, without its overhead)
        w_row = w.reshape(1, n)
        self.C += np.dot(w_row, Psi.reshape(n, 16)).reshape(4, 4)
        self.G += np.dot(w_row, Gr.reshape(n, 16)).reshape(4, 4)
        # c += 1/4 ∫ ||Gamma||^2 dt, torque block (2 |M|^2) and force column (2 |F|^2) apart
        self.c_torque += 0.25 * float(w @ rows.MM[start:stop])
        self.c_force += 0.5 * float(w @ rows.FF[start:stop])
        if rows.D is not None:
            # Xd += ∫ Psi^T dGamma dt, Gd += ∫ dGamma dt, e, a as c (torque, force apart)
            D = rows.D[start:stop]
            self.Xd += wPsi.T @ D.reshape(4 * n, 4)
            self.Gd += np.dot(w_row, D.reshape(n, 16)).reshape(4, 4)
            self.e_torque += 0.25 * float(w @ rows.MD[start:stop])
            self.e_force += 0.5 * float(w @ rows.FD[start:stop])
            self.a_torque += 0.25 * float(w @ rows.DD_M[start:stop])
            self.a_force += 0.5 * float(w @ rows.DD_F[start:stop])
        self.duration += float(w.sum())
        self.count += n

    # ------------------------------------------------------------------ algebra of sums
    def _map(self, f_matrix, f_scalar) -> FayetSums:  # noqa: ANN001 - two small callables
        out = FayetSums(count=self.count)
        for name in _ARRAYS:
            setattr(out, name, f_matrix(name, getattr(self, name)))
        for name in _SCALARS:
            setattr(out, name, f_scalar(name, getattr(self, name)))
        return out

    def merge(self, other: FayetSums) -> FayetSums:
        """Sums of the union of two disjoint sample sets."""
        merged = self._map(
            lambda k, v: v + getattr(other, k), lambda k, v: v + float(getattr(other, k))
        )
        merged.count = self.count + other.count
        return merged

    def scaled(self, factor: float) -> FayetSums:
        """All integrals times ``factor`` (exponential forgetting); the count is kept."""
        f = float(factor)
        return self._map(lambda k, v: v * f, lambda k, v: v * f)

    def copy(self) -> FayetSums:
        return self.scaled(1.0)

    def weighted(self, force_weight: float) -> FayetSums:
        """Sums of the problem with the force residual weighted by ``s = force_weight``.

        ``J_s(Z) = 1/4 ∫ ||S (A(H) + K - Gamma) S||^2`` with ``S = diag(1, 1, 1, s)`` weighs
        the torque residual 1 and the force residual ``s^2``; it is the paper's J of
        ``Psi' = S Psi S^-1``, ``Gamma' = S Gamma S`` for ``Z' = S Z S`` (a change of the
        length unit, s in m; s = 1 is the paper's J) (M22)-(M24), (M35). The last row of Psi
        is zero, so
        ``P' = S^-1 P S^-1``, ``Q'_ijkl = Q_ijkl s_i s_k / (s_j s_l)``, ``X' = S^-1 X S``,
        ``C' = S C S^-1``, ``G' = S G S``, ``c' = c_torque + s^2 c_force``.
        """
        s = float(force_weight)
        d = np.array([1.0, 1.0, 1.0, s])
        f = (d[:, None] / d[None, :]).reshape(16)
        S, Si = np.diag(d), np.diag(1.0 / d)
        out = self.copy()
        out.P = Si @ self.P @ Si
        out.Q = self.Q * np.outer(f, f)
        out.X = Si @ self.X @ S
        out.C = S @ self.C @ Si
        out.G = S @ self.G @ S
        out.c_force = s * s * self.c_force
        # the same for dGamma as for Gamma: Xd' = S^-1 Xd S, Gd' = S Gd S
        out.Xd = Si @ self.Xd @ S
        out.Gd = S @ self.Gd @ S
        out.e_force = s * s * self.e_force
        out.a_force = s * s * self.a_force
        return out

    def shifted(self, lag: float) -> FayetSums:
        """The sums of the wrench taken ``lag`` seconds later, to first order:
        ``Gamma -> Gamma + lag dGamma`` (M50): ``X + lag Xd``, ``G + lag Gd``,
        ``c + 2 lag e + lag^2 a``. (A sensor whose stamps are late by ``lag``.)"""
        d = float(lag)
        out = self.copy()
        out.X = self.X + d * self.Xd
        out.G = self.G + d * self.Gd
        out.c_torque = self.c_torque + 2 * d * self.e_torque + d * d * self.a_torque
        out.c_force = self.c_force + 2 * d * self.e_force + d * d * self.a_force
        return out

    @property
    def B_lag(self) -> NDArray[np.float64]:
        """``B_d = sym(Xd) + 1/2 Gd``: how B moves with the lag (M51)."""
        return _sym(self.Xd) + 0.5 * self.Gd

    @property
    def e(self) -> float:
        return self.e_torque + self.e_force

    @property
    def a(self) -> float:
        return self.a_torque + self.a_force

    # ------------------------------------------------------------------ J, L, gradient
    def L(self, Z: ArrayLike) -> NDArray[np.float64]:
        """The linear map L of J (module docstring; the paper's L when K = 0), on a general
        4x4 Z (or a stack (..., 4, 4)): symmetric part from H, antisymmetric from K."""
        Z = np.asarray(Z, dtype=np.float64)
        H, K = _sym(Z), _skew(Z)
        S = np.einsum('ijkl,...jk->...il', self.Q.reshape(4, 4, 4, 4), H)
        PH = self.P @ H
        CH = self.C @ H
        # L_H = 1/2 (P H + H P - S - S^T) + 1/2 (C^T K - K C)
        L_H = 0.5 * (PH + np.swapaxes(PH, -1, -2) - S - np.swapaxes(S, -1, -2))
        L_H += 0.5 * (self.C.T @ K - K @ self.C)
        # L_K = 1/2 (C H - H C^T) + T/2 K
        L_K = 0.5 * (CH - np.swapaxes(CH, -1, -2)) + 0.5 * self.duration * K
        return L_H + L_K

    @property
    def B(self) -> NDArray[np.float64]:
        """``B = sym(X) + 1/2 G`` (module docstring)."""
        return _sym(self.X) + 0.5 * self.G

    def gradient(self, Z: ArrayLike, layout: Layout = INERTIAL) -> NDArray[np.float64]:
        """``grad J(Z) = L(Z) - B`` in the layout's subspace."""
        return layout.project(self.L(Z) - self.B)

    def J(self, Z: ArrayLike) -> float:
        """``J(Z) = 1/2 <Z, L(Z)> - <B, Z> + c``; never below 0 up to rounding."""
        Z = np.asarray(Z, dtype=np.float64)
        return 0.5 * inner(Z, self.L(Z)) - inner(self.B, Z) + self.c

    def J_parts(self, Z: ArrayLike) -> tuple[float, float]:
        """``(J_torque, J_force)``: the torque and force parts of J(Z) (J is their sum)."""
        Z = np.asarray(Z, dtype=np.float64)
        S2 = weight_matrix(2.0)
        J1 = self.J(Z)
        J2 = self.weighted(2.0).J(S2 @ Z @ S2)  # = J_torque + 4 J_force
        J_force = (J2 - J1) / 3.0
        return J1 - J_force, J_force

    def normal_equations(
        self, layout: Layout = INERTIAL
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(N, b)``: ``J = 1/2 x^T N x - b^T x + c`` in the layout's coordinates x; (n, n),
        (n,). ``N_ab = <E_a, L(E_b)>``, ``b_a = <E_a, B>``."""
        N, b = normal_equations_of(
            self.P[None], self.Q[None], self.X[None], self.C[None], self.G[None],
            np.array([self.duration]), layout,
        )  # fmt: skip
        return N[0], b[0]

    # ------------------------------------------------------------------ persistence
    def to_arrays(self) -> dict[str, NDArray[np.float64]]:
        """Plain arrays for persistence (``numpy.savez``)."""
        return {f.name: np.array(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> FayetSums:
        """Inverse of :meth:`to_arrays`; checks keys, shapes and finiteness."""
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in arrays:
                raise ValueError(
                    f'Expected array `{f.name}` in the sums, got keys {sorted(arrays)}.'
                )
            value = np.asarray(arrays[f.name])
            shape = _SHAPES.get(f.name, ())
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(
                    f'Expected `{f.name}` finite with shape {shape}, got {value.shape}.'
                )
            if shape:
                values[f.name] = np.array(value, dtype=np.float64)
            else:
                values[f.name] = int(value) if f.name == 'count' else float(value)
        return cls(**values)


_SHAPES = {
    'P': (4, 4), 'Q': (16, 16), 'X': (4, 4), 'C': (4, 4), 'G': (4, 4), 'Xd': (4, 4),
    'Gd': (4, 4),
}  # fmt: skip
_ARRAYS = tuple(_SHAPES)
_SCALARS = ('c_torque', 'c_force', 'e_torque', 'e_force', 'a_torque', 'a_force', 'duration')


def normal_equations_of(
    P: NDArray[np.float64],
    Q: NDArray[np.float64],
    X: NDArray[np.float64],
    C: NDArray[np.float64],
    G: NDArray[np.float64],
    T: NDArray[np.float64],
    layout: Layout = INERTIAL,
    force_weight: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normal equations ``(N, b)``, (k, n, n) and (k, n), of a stack of k sums given as their
    arrays (P, X, C, G: (k, 4, 4), Q: (k, 16, 16), T: (k,)), of the problem with the force
    residual weighted by ``force_weight`` (:meth:`FayetSums.weighted`), in the coordinates x
    of the layout's (unweighted) unknowns: with ``pack(S Z S) = D x``, ``N = D N' D``,
    ``b = D b'``. One vectorised computation for many blocks of data (the uncertainty closes
    one a second)."""
    E = layout.basis  # (n, 4, 4)
    s = float(force_weight)
    if s != 1.0:
        d = np.array([1.0, 1.0, 1.0, s])
        f = (d[:, None] / d[None, :]).reshape(16)
        S, Si = np.diag(d), np.diag(1.0 / d)
        P, Q, X = Si @ P @ Si, Q * np.outer(f, f), Si @ X @ S
        C, G = S @ C @ Si, S @ G @ S
    H, K = _sym(E), _skew(E)
    Q4 = Q.reshape(-1, 4, 4, 4, 4)
    # L(E_b) for every block k and basis matrix b (FayetSums.L, batched): (k, n, 4, 4)
    St = np.einsum('kijml,njm->knil', Q4, H)
    PH = np.einsum('kij,njl->knil', P, H)
    CH = np.einsum('kij,njl->knil', C, H)
    CtK = np.einsum('kji,njl->knil', C, K)
    KC = np.einsum('nij,kjl->knil', K, C)
    LE = 0.5 * (PH + np.swapaxes(PH, -1, -2) - St - np.swapaxes(St, -1, -2))
    LE += 0.5 * (CtK - KC) + 0.5 * (CH - np.swapaxes(CH, -1, -2))
    LE += 0.5 * T[:, None, None, None] * K[None]
    N = np.einsum('aij,kbij->kab', E, LE)
    b = np.einsum('aij,kij->ka', E, _sym(X) + 0.5 * G)
    N = 0.5 * (N + np.swapaxes(N, 1, 2))
    if s != 1.0:
        D = _scaling(layout, s)
        N, b = N * np.outer(D, D), b * D
    return N, b


def _scaling(layout: Layout, s: float) -> NDArray[np.float64]:
    # S E_a S = D_a E_a for every basis matrix (S is diagonal): the weighted coordinates
    Sw = weight_matrix(s)
    return np.diagonal(layout.pack(Sw @ layout.basis @ Sw)).copy()


def rhs_of(
    X: NDArray[np.float64],
    G: NDArray[np.float64],
    layout: Layout = INERTIAL,
    force_weight: float = 1.0,
) -> NDArray[np.float64]:
    """The right-hand sides ``b`` (k, n) of :func:`normal_equations_of` for stacks of X and G
    (k, 4, 4) alone (e.g. Xd, Gd: how b moves with a clock offset)."""
    s = float(force_weight)
    if s != 1.0:
        S, Si = weight_matrix(s), weight_matrix(1.0 / s)
        X, G = Si @ X @ S, S @ G @ S
    b = np.einsum('aij,kij->ka', layout.basis, _sym(X) + 0.5 * G)
    return b * _scaling(layout, s) if s != 1.0 else b
