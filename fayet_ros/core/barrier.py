"""The least-squares estimate under H ≻ 0, and under a prior's terms: a log-det barrier whose
Newton steps are solved on the small dense matrix of the layout's coordinates, densely once
Cholesky shows it positive definite (docs/method.md §3.8, §3.14).

H ≻ 0 is exactly the condition for (m, c, I) to belong to a real mass distribution (the
paper's section 2; Wensing, Kim & Slotine 2017); the problem is convex (M26)-(M27)::

    F_mu(Z) = J(Z) - mu log det H
    grad F_mu = grad J(Z) - mu H^-1              (H^-1 in the symmetric part)
    Newton step D:  L(D) + mu H^-1 sym(D) H^-1 = -grad F_mu(Z)

``mu`` falls by a factor 10 per outer iteration down to ``mu_final`` relative to ``c`` (the
scale of J); the duality gap ``4 mu`` bounds how far J is above its constrained minimum. A
warm start begins at the smallest mu whose central point it is near (its Newton decrement).
With a prior (:class:`Terms`) F gains the bounding conditions and the Bregman term (M42).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import check_consistency
from fayet_ros.core.layout import INERTIAL, Layout
from fayet_ros.core.solvers import SolverSettings, SymmetricPart, matrix_cg, solve
from fayet_ros.core.sums import FayetSums

__all__ = ['ConstrainedResult', 'Terms', 'NO_TERMS', 'consistent_solve']


@dataclass(frozen=True)
class ConstrainedResult(SymmetricPart):
    """``Z``: the consistent estimate (``H`` its symmetric part); ``Z_unconstrained``: the
    plain least-squares one; ``active``: whether the constraint changed anything;
    ``distance``: relative Frobenius distance between the two H; ``J_increase``: relative
    increase of J paid for consistency; ``newton_steps``, ``cg_iterations``: work done;
    ``path``: ``(mu / c, Z)`` where the centring at each mu above the last ended, largest mu
    first (the warm start of a nearby problem: :func:`consistent_solve`)."""

    Z: NDArray[np.float64]
    Z_unconstrained: NDArray[np.float64]
    active: bool
    distance: float
    J_increase: float
    newton_steps: int
    cg_iterations: int
    path: tuple[tuple[float, NDArray[np.float64]], ...] = ()

    @property
    def H_unconstrained(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z_unconstrained + self.Z_unconstrained.T)


def _logdet(H: NDArray[np.float64]) -> float | None:
    """log det H, or None if H is not positive definite."""
    try:
        C = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return None
    return 2.0 * float(np.log(np.diag(C)).sum())


# Smallest eigenvalue of a published H relative to its largest: a thin plate is far above it,
# and below it the barrier's Newton systems lose their precision
_FLOOR = 1e-10
# Relative eigenvalue floor of the barrier's cold start (an interior point near the
# unconstrained H)
_INTERIOR = 1e-3
_NEWTON_STEPS = 50  # per barrier parameter, at most
# A last centring ends at a step this many times shorter than its damped Newton step
_CRAWL = 1e-3
_MU_START = 1e-2  # barrier parameter of a cold start, relative to c
_MU_WARM = 1e3  # ... of a warm start, relative to mu_final
# Largest Newton decrement (squared, of F_mu / mu) of a point near the central path: a warm
# start, or where the centring at a mu above the last one stops
_CENTRED = 1.0


def _sym(Z: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (Z + np.swapaxes(Z, -1, -2))


def _with_H(Z: NDArray[np.float64], H: NDArray[np.float64]) -> NDArray[np.float64]:
    """Z with its symmetric part replaced by H (the bias part kept)."""
    return Z - _sym(Z) + H


def _floored(H: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(_sym(H))
    if w[0] >= _FLOOR * w[-1]:
        return _sym(H)
    return (V * np.maximum(w, _FLOOR * w[-1])) @ V.T


def _at_floor(H: NDArray[np.float64]) -> bool:
    """Whether H's smallest eigenvalue is at the floor below which no barrier step is
    taken (relative to its largest)."""
    w = np.linalg.eigvalsh(H)
    return bool(w[0] <= _FLOOR * w[-1])


def _inside(H: NDArray[np.float64], terms: Terms) -> NDArray[np.float64]:
    """H, moved towards the interior body of the same mass (a convex combination: still
    ≻ 0) just enough that every ``tr(Q_k H) >= 0`` holds again where the eigenvalue floor
    broke one (by rounding: the move is as small)."""
    if terms.interior is None or not terms.Q.shape[0]:
        return H
    t = np.einsum('kij,ij->k', terms.Q, H)
    if np.all(t >= 0) or not H[3, 3] > 0:
        return H
    P = (H[3, 3] / terms.interior[3, 3]) * terms.interior
    t_in = np.einsum('kij,ij->k', terms.Q, P)
    out = t < 0
    share = min(2.0 * float(np.max(-t[out] / (t_in[out] - t[out]))), 1.0)
    return (1.0 - share) * H + share * P


def _interior_start(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """A positive definite matrix near H: eigenvalues lifted to a small positive floor."""
    w, V = np.linalg.eigh(_sym(H))
    scale = max(float(np.abs(w).max()), 1e-12)
    w = np.maximum(w, _INTERIOR * scale)
    return (V * w) @ V.T


@dataclass(frozen=True)
class Terms:
    """The terms added to J (docs/method.md §3.14), in the coordinates being solved (the
    weighted ones of (M23): ``Q' = S^-1 Q S^-1``, ``H0' = S H0 S``, ``interior' = S H S``).

    - ``Q`` (k, 4, 4): bounding conditions ``tr(Q_k H) >= 0``, each a barrier term
      ``-mu log tr(Q_k H)``; ``interior``: H per unit mass of a body strictly inside them
    - ``H0`` (4, 4), ``weight`` w >= 0: the Bregman term ``w D(H || H0)`` (w = 0: none)
    """

    Q: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))
    interior: NDArray[np.float64] | None = None
    H0: NDArray[np.float64] | None = None
    weight: float = 0.0

    @property
    def regularised(self) -> bool:
        return self.H0 is not None and self.weight > 0

    def feasible(self, H: NDArray[np.float64]) -> bool:
        """H ≻ 0 and every bounding condition strictly positive."""
        return _logdet(H) is not None and bool(np.all(np.einsum('kij,ij->k', self.Q, H) > 0))


NO_TERMS = Terms()


def _start(Z_u: NDArray[np.float64], terms: Terms, layout: Layout) -> NDArray[np.float64]:
    """A strictly feasible start near the unconstrained Z_u: its H lifted to H ≻ 0, then
    moved towards the uniform body of the bounds (of the same mass) until inside them."""
    H = _interior_start(_sym(Z_u))
    if terms.feasible(H) or terms.interior is None:
        return _with_H(Z_u, H)
    mass = abs(float(Z_u[3, 3])) or 1.0
    inside = mass * terms.interior
    margin = 1e-3 * np.einsum('kij,ij->k', terms.Q, inside)
    for theta in 0.5 ** np.arange(1, 30):  # H_theta = (1 - theta) inside + theta H
        cand = (1.0 - theta) * inside + theta * H
        if _logdet(cand) is not None and np.all(np.einsum('kij,ij->k', terms.Q, cand) > margin):
            return _with_H(Z_u, cand)
    return _with_H(Z_u, inside)


class _Barrier:
    """``F_mu`` of (M42) for one problem, and its damped Newton steps, in the layout's
    coordinates x (``Z = Σ x_a E_a``): every term is a function of the (n,) vector, the
    Newton system the small dense (n, n) matrix of (M42)."""

    def __init__(
        self, sums: FayetSums, layout: Layout, settings: SolverSettings, terms: Terms
    ) -> None:
        self.sums, self.layout, self.precondition = sums, layout, settings.precondition
        self.Q = terms.Q
        self.scale = max(sums.c, 1e-300)
        self.w = terms.weight if terms.regularised else 0.0
        H0 = terms.H0 if terms.regularised else None
        self.H0inv = np.zeros((4, 4)) if H0 is None else np.asarray(np.linalg.inv(H0), np.float64)
        self.inner_settings = SolverSettings(rtol=1e-10, max_iterations=settings.max_iterations)
        self.N, self.b = sums.normal_equations(layout)
        self.E = layout.basis.reshape(layout.n, 16)
        self.sym_basis = _sym(layout.basis)
        self.S = self.sym_basis.reshape(layout.n, 16)  # H(x) = (x @ S) as a 4x4
        self.QE = np.einsum('kij,aij->ka', self.Q, self.sym_basis)  # <Q_k, E_a>
        self.h0 = self.E @ self.H0inv.reshape(16)  # <E_a, H0^-1>
        self.newton_steps = self.cg_iterations = 0
        self.stalled = False
        self.last_t = 1.0  # the step length the last line search took
        self._root: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        # the tests of centred(), by (mu, x): the Newton step and H^-1/2 there, taken by the
        # first Newton step of a centring that starts at a tested point
        self._tested: dict[tuple[float, bytes], tuple[tuple, NDArray[np.float64]]] = {}

    def H(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return (x @ self.S).reshape(4, 4)

    def value(self, x: NDArray[np.float64], mu: float) -> float | None:
        """F = J + w (tr(H0^-1 H) - log det H) - mu log det H - mu Σ log tr(Q_k H) (M42);
        None outside the domain, whose edge in the cone is the eigenvalue floor (where the
        Newton steps stop: a step that crosses it is shortened instead)."""
        wH = np.linalg.eigvalsh(self.H(x))
        if not wH[0] > _FLOOR * wH[-1]:
            return None
        ld = float(np.log(wH).sum())
        w = self.w
        F = float(x @ (0.5 * (self.N @ x) - self.b)) + self.sums.c - (w + mu) * ld
        if w:
            F += w * float(self.h0 @ x)
        if self.QE.shape[0]:
            t = self.QE @ x
            if t.min() <= 0:
                return None
            F -= mu * float(np.log(t).sum())
        return F

    def newton_step(
        self, x: NDArray[np.float64], mu: float
    ) -> tuple[NDArray[np.float64], float] | None:
        """The Newton step d of F_mu at x and the Newton decrement squared; None when H is at
        the numerical boundary, where no barrier step is meaningful."""
        tested = self._tested.get((mu, x.tobytes()))
        if tested is not None:
            self._root = (x, tested[1])
            self.newton_steps += 1
            return tested[0]
        w = self.w
        wH, V = np.linalg.eigh(self.H(x))
        if wH[0] <= _FLOOR * wH[-1]:
            return None
        Hinv = (V / wH) @ V.T
        self._root = (x, (V / np.sqrt(wH)) @ V.T)  # H^-1/2, for the step's limit
        t = self.QE @ x
        # grad F = grad J + w H0^-1 - (w + mu) H^-1 - mu Σ Q_k / t_k, as <E_a, grad F>
        grad = self.N @ x - self.b + w * self.h0 - (w + mu) * (self.S @ Hinv.reshape(16))
        # the Newton matrix (M42): A = N + (w + mu) <E_a, H^-1 E_b H^-1>
        # + mu Σ_k <Q_k, E_a><Q_k, E_b> / t_k^2, the middle term as S (H^-1 ⊗ H^-1) S^T
        kron = (Hinv[:, None, :, None] * Hinv[None, :, None, :]).reshape(16, 16)
        A = self.N + (w + mu) * (self.S @ kron @ self.S.T)
        if self.Q.shape[0]:
            grad = grad - mu * ((1.0 / t) @ self.QE)
            A = A + (self.QE.T * (mu / t**2)) @ self.QE
        d = self._solve(A, -grad)
        self.newton_steps += 1
        return d, -float(grad @ d)

    def _solve(self, A: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """``A d = r`` by a dense solve of the unit-diagonal A (its curvatures span orders of
        magnitude between the bias and the inertia), once its Cholesky factorization shows
        it positive definite; the paper's CG where it is not."""
        diagonal = np.diag(A)
        if np.all(diagonal > 0):
            s = 1.0 / np.sqrt(diagonal)
            unit = A * s[:, None] * s
            try:
                np.linalg.cholesky(unit)  # the test of positive definiteness
            except np.linalg.LinAlgError:
                pass
            else:
                return s * np.linalg.solve(unit, s * r)
        step = matrix_cg(
            A, r, layout=self.layout, settings=self.inner_settings, precondition=self.precondition
        )
        self.cg_iterations += step.iterations
        return self.layout.pack(step.Z)

    def step_limit(self, Z: NDArray[np.float64], D: NDArray[np.float64]) -> float:
        """The largest t with ``H + t dH ≻ 0`` and every ``tr(Q_k (H + t dH)) > 0`` (inf: no
        limit) for 4x4 ``Z`` and ``D``: the cone's from the generalized eigenvalues of
        (H, dH), the smallest eigenvalue lam of ``C^-1 dH C^-T`` (``H = C C^T``) giving
        ``t = -1 / lam``."""
        H, dH = _sym(Z), _sym(D)
        Ci = np.linalg.inv(np.linalg.cholesky(H))
        return self._limit(Ci @ dH @ Ci.T, np.einsum('kij,ij->k', self.Q, H),
                           np.einsum('kij,ij->k', self.Q, dH))  # fmt: skip

    def _limit(
        self, congruent: NDArray[np.float64], t: NDArray[np.float64], q: NDArray[np.float64]
    ) -> float:
        """:meth:`step_limit` from ``R dH R^T`` (``R^T R = H^-1``), the conditions' values
        ``t`` and their rates ``q`` along the step."""
        lam = float(np.linalg.eigvalsh(congruent)[0])
        limit = -1.0 / lam if lam < 0 else np.inf
        falling = q < 0
        if np.any(falling):
            limit = min(limit, float(np.min(t[falling] / -q[falling])))
        return limit

    def line_search(
        self,
        x: NDArray[np.float64],
        d: NDArray[np.float64],
        decrement: float,
        mu: float,
        F0: float | None = None,
    ) -> tuple[NDArray[np.float64], float] | None:
        """Backtracking from x along d: the first point that stays feasible and decreases
        F_mu enough (Armijo), and F_mu there; None when the step shrinks to nothing. The
        halvings that would leave the domain (:meth:`step_limit`) are skipped without
        evaluating F. ``F0``: F_mu at x if known."""
        if F0 is None:
            F0 = self.value(x, mu)
        assert F0 is not None  # x is strictly feasible here
        t_step = 1.0
        root = self._root[1] if self._root is not None and self._root[0] is x else None
        if root is None:
            limit = self.step_limit(self.H(x), self.H(d))
        else:  # H^-1/2 from the Newton step's eigenvalues
            limit = self._limit(root @ self.H(d) @ root, self.QE @ x, self.QE @ d)
        while t_step > 1e-12 and t_step >= limit:
            t_step *= 0.5
        while t_step > 1e-12:
            cand = x + t_step * d
            Fc = self.value(cand, mu)
            if Fc is not None and Fc <= F0 - 0.25 * t_step * decrement:
                self.last_t = t_step
                return cand, Fc
            t_step *= 0.5
        return None

    def centred(self, x: NDArray[np.float64], mu: float) -> bool:
        """Whether x is near enough the central path's point of mu that Newton converges
        from it at once: the Newton decrement of the self-concordant F_mu / mu below
        ``_CENTRED`` (a warm start beside the path crawls along the cone's edge)."""
        step = self.newton_step(x, mu)
        self.newton_steps -= step is not None  # a test, not a step taken
        if step is not None and self._root is not None:
            self._tested[mu, x.tobytes()] = (step, self._root[1])
        return step is not None and step[1] <= _CENTRED * mu

    def centre(
        self, x: NDArray[np.float64], mu: float, *, final: bool = True
    ) -> NDArray[np.float64]:
        """Newton on F_mu from x, to the central path's point of this mu; not ``final``: only
        near it (:meth:`centred`), where the next mu's Newton steps converge from as well;
        ``final``: also where a step came out ``_CRAWL`` times shorter than its damped Newton
        step (held by the eigenvalue floor or F's rounding, not by F). ``stalled`` is set when
        a centring above the last mu ends before it is near."""
        F = None
        for i in range(_NEWTON_STEPS):
            step = self.newton_step(x, mu)
            if step is None:
                break
            d, decrement = step
            if decrement <= 1e-12 * self.scale and (i or not final):
                # converged: a line search could only fail on rounding (the last mu's takes
                # one step at least: from near its point, one Newton step is exact)
                return x
            if not final and decrement <= _CENTRED * mu:
                return x
            moved = self.line_search(x, d, decrement, mu, F)
            if moved is None:
                break
            x, F = moved
            weight = self.w + mu
            if final and weight > 0 and self.last_t < _CRAWL / (1 + np.sqrt(decrement / weight)):
                # F_mu / (w + mu) is self-concordant: in exact arithmetic the backtracking
                # stops above half its damped step 1 / (1 + lam); far below it, the
                # eigenvalue floor or F's rounding holds the step, and the next ones crawl
                break
        self.stalled = self.stalled or not final
        return x


def _first_point(
    Z0: ArrayLike | None, Z_u: NDArray[np.float64], terms: Terms, layout: Layout, mu_final: float
) -> tuple[NDArray[np.float64], float]:
    """Where the barrier starts and its first mu (relative to c): ``Z0`` when strictly
    feasible and off the eigenvalue floor (the last window's consistent Z, already near the
    central path's end), else a point near the unconstrained ``Z_u`` (a start at the floor
    would stop the Newton steps before the first)."""
    start = None if Z0 is None else layout.project(np.asarray(Z0, dtype=np.float64))
    if start is None or not terms.feasible(_sym(start)) or _at_floor(_sym(start)):
        return _start(Z_u, terms, layout), _MU_START
    return start, _MU_WARM * mu_final


def _on_path(
    barrier: _Barrier,
    path: Sequence[tuple[float, NDArray[np.float64]]],
    layout: Layout,
    terms: Terms,
) -> tuple[NDArray[np.float64], float] | None:
    """The point of ``path`` (largest mu first) at the smallest mu below the cold start's
    that is near this problem's central point of that mu, and that mu; None: none is.
    Walked down from the largest: the path of a problem whose data differ a little stays
    near this one's where mu is large, and leaves it where H approaches the cone's edge."""
    found = None
    for mu_rel, Z in path:
        if mu_rel >= _MU_START:
            continue
        Z = layout.project(Z)
        x, mu = layout.pack(Z), mu_rel * barrier.scale
        if not terms.feasible(_sym(Z)) or _at_floor(_sym(Z)) or not barrier.centred(x, mu):
            break
        found = (Z, mu)
    return found


def _follow(
    barrier: _Barrier, x: NDArray[np.float64], mu: float, mu_final: float, w: float, bounded: bool
) -> tuple[NDArray[np.float64], list[tuple[float, NDArray[np.float64]]]]:
    """The central path from x at mu (absolute) down to ``mu_final`` (relative to c): the end
    and the points where each mu above it ended (:attr:`ConstrainedResult.path`)."""
    scale, layout = barrier.scale, barrier.layout
    if not bounded and w >= mu:
        # the Bregman term's own -w log det H keeps H ≻ 0 (and is stronger than the
        # barrier would be): no barrier, one Newton solve
        mu = mu_final = 0.0
    points: list[tuple[float, NDArray[np.float64]]] = []
    while True:
        final = mu == 0.0 or (mu <= mu_final * scale and not (w > 0 and not bounded))
        x = barrier.centre(x, mu, final=final)
        if final:
            return x, points
        points.append((mu / scale, layout.unpack(x)))
        # with the Bregman term alone the path ends at mu = 0: its -w log det H is the
        # only barrier left
        mu = 0.0 if mu <= mu_final * scale else 0.1 * mu


def consistent_solve(
    sums: FayetSums,
    Z0: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
    mu_final: float = 1e-9,
    unconstrained: NDArray[np.float64] | None = None,
    terms: Terms = NO_TERMS,
    path: Sequence[tuple[float, NDArray[np.float64]]] = (),
) -> ConstrainedResult:
    """``argmin J(Z) + w D(H || H0) s.t. H = sym(Z) ≻ 0 and tr(Q_k H) >= 0`` (the terms
    only when given), warm-started from ``Z0`` when it is strictly feasible (and from
    ``unconstrained``, the plain least-squares solution, if already known), or from the
    ``path`` of a nearby problem's solve (:attr:`ConstrainedResult.path`, the last window's):
    at its smallest mu whose point is near this problem's central path. Without a prior
    body, an unconstrained solution that satisfies every condition is returned unchanged."""
    if unconstrained is None:
        unconstrained = solve(sums, Z0, layout=layout, settings=settings).Z
    Z_u = layout.project(unconstrained)
    H_u = _sym(Z_u)
    inside = bool(np.all(np.einsum('kij,ij->k', terms.Q, H_u) > 0))
    if not terms.regularised and inside and check_consistency(H_u).positive_definite:
        return ConstrainedResult(Z_u, Z_u, False, 0.0, 0.0, 0, 0)
    J_u = sums.J(Z_u)
    barrier = _Barrier(sums, layout, settings, terms)
    scale, w, bounded = barrier.scale, barrier.w, bool(terms.Q.shape[0])
    Z, mu = _first_point(Z0, Z_u, terms, layout, mu_final)
    mu *= scale
    on_path = _on_path(barrier, path, layout, terms)
    if on_path is not None:
        Z, mu = on_path
    elif mu < _MU_START * scale:
        # a warm start at the smallest mu whose centre it is near, else a cold one
        x0 = layout.pack(Z)
        while mu < _MU_START * scale and not barrier.centred(x0, mu):
            mu *= 10.0
        if mu >= _MU_START * scale:
            Z, mu = _start(Z_u, terms, layout), _MU_START * scale
    x, points = _follow(barrier, layout.pack(Z), mu, mu_final, w, bounded)
    if barrier.stalled and mu < _MU_START * scale:
        # a warm start that was not near enough after all: cold
        barrier.stalled = False
        x, points = _follow(
            barrier, layout.pack(_start(Z_u, terms, layout)), _MU_START * scale, mu_final, w,
            bounded,
        )  # fmt: skip
    Z = layout.unpack(x)
    Z = _with_H(Z, _inside(_floored(_sym(Z)), terms))
    J_c = sums.J(Z)
    H = _sym(Z)
    distance = float(np.linalg.norm(H - H_u) / max(np.linalg.norm(H), 1e-300))
    return ConstrainedResult(
        Z, Z_u, True, distance, float((J_c - J_u) / max(abs(J_u), 1e-300)),
        barrier.newton_steps, barrier.cg_iterations, tuple(points),
    )  # fmt: skip
