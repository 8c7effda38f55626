"""Priors on the body (docs/method.md §3.14): the geometry against closed forms and another
library, the barrier and Bregman solves against oracles, the weight chosen by the evidence,
and the command line's options, JSON and one-line errors."""

from __future__ import annotations

from dataclasses import replace
import json
import warnings

import numpy as np
import pytest
from support import BAGS, GRAVITY, preprocess, run_cli, sums_of

from fayet_ros import sim
from fayet_ros.core import barrier as barrier_module
from fayet_ros.core import estimator as estimator_module
from fayet_ros.core import fayet, rotations
from fayet_ros.core import posterior as posterior_module
from fayet_ros.core.barrier import Terms, consistent_solve
from fayet_ros.core.estimator import Estimator
from fayet_ros.core.geometry import mesh_pseudo_inertia, min_volume_ellipsoid, open_edges
from fayet_ros.core.inertia import from_pseudo_inertia
from fayet_ros.core.layout import INERTIAL, WITH_BIAS
from fayet_ros.core.priors import (
    Bounds,
    Prior,
    PriorBody,
    PriorError,
    bregman,
    bregman_hessian,
    log_wishart_normaliser,
)
from fayet_ros.core.solvers import solve
from fayet_ros.core.uncertainty import uncertainty, weighted_normal_equations
from fayet_ros.pipeline import prior_files
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.offline import OFFLINE
from fayet_ros.pipeline.parameters import PARAMETERS, settings_from
from fayet_ros.pipeline.recordings import write_recording
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch

TOOLS = {t.name: t for t in sim.TOOLS}
FT_NOISE = sim.Noise(force=0.2, torque=0.01)


def inertia_error(p, truth) -> float:
    return float(np.linalg.norm(p.inertia - truth.inertia) / np.linalg.norm(truth.inertia))


def tool_recording(tool: sim.Tool, seed: int, noise=FT_NOISE) -> sim.Recording:
    rng = np.random.default_rng(seed)
    motion = sim.stop_and_go(rng, rest_time=0.75)
    return sim.stop_and_go_experiment(
        gravity=GRAVITY, wrench_frame='body', noise=noise, rng=rng, body=tool.body, motion=motion
    )


def identify(rec: sim.Recording, prior: Prior | None):
    ident = Identifier(replace(OFFLINE, estimator=replace(OFFLINE.estimator, prior=prior)))
    ident.push(
        PoseBatch(rec.pose_stamps, rec.positions, rec.quaternions),
        WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
    )
    return ident.flush(cold=True), ident.estimator


def mesh_prior(tool: sim.Tool) -> Prior:
    V, F = tool.mesh()
    return Prior(body=PriorBody(tuple(mesh_pseudo_inertia(V, F).ravel()), True, 'mesh', 'test'))


# ---------------------------------------------------------------------------- geometry
def test_box_conditions_are_the_slab_integrals():
    rng = np.random.default_rng(0)
    lo, hi = np.array([-0.1, -0.02, 0.0]), np.array([0.2, 0.03, 0.01])
    r = rng.uniform(lo, hi, size=(50, 3))
    m = rng.uniform(0.1, 1.0, size=50)
    H = np.einsum('k,ki,kj->ij', m, np.c_[r, np.ones(50)], np.c_[r, np.ones(50)])
    b = Bounds.box(lo, hi)
    expected = np.einsum('k,ki->i', m, (r - lo) * (hi - r))
    np.testing.assert_allclose(b.margins(H), expected, rtol=1e-12)
    assert b.satisfied(H)
    # one point mass outside the box along y breaks the y slab only
    out = np.r_[0.0, 0.05, 0.005, 1.0]
    H_out = H + 50.0 * np.outer(out, out)
    assert not b.satisfied(H_out) and b.margins(H_out)[1] < 0 < b.margins(H_out)[[0, 2]].min()
    # the interior is the uniform box, strictly inside (margins (hi - lo)^2 / 6 per kg)
    interior = np.array(b.interior).reshape(4, 4)
    np.testing.assert_allclose(b.margins(interior), (hi - lo) ** 2 / 6, rtol=1e-12)


def test_mesh_pseudo_inertia_against_closed_forms_and_trimesh():
    trimesh = pytest.importorskip('trimesh')
    part = sim.Part((0.3, 0.1, 0.05), (0.1, -0.02, 0.03), 1000.0)
    V, F = part.mesh()
    np.testing.assert_allclose(
        mesh_pseudo_inertia(V, F, density=1000.0), part.body().pseudo_inertia, rtol=1e-12
    )
    # inward normals give the same solid
    np.testing.assert_allclose(mesh_pseudo_inertia(V, F[:, ::-1]), mesh_pseudo_inertia(V, F))
    for tool in sim.TOOLS:  # against trimesh's mass properties (another implementation)
        V, F = tool.mesh()
        H = mesh_pseudo_inertia(V, F)
        mesh = trimesh.Trimesh(V, F, process=False)
        p = from_pseudo_inertia(H)
        assert H[3, 3] == pytest.approx(mesh.volume, rel=1e-12)
        np.testing.assert_allclose(p.com, mesh.center_mass, atol=1e-12)
        np.testing.assert_allclose(p.inertia / H[3, 3], mesh.moment_inertia / mesh.volume,
                                   rtol=1e-9, atol=1e-15)  # fmt: skip
        # the prism's second moment is the cylinder's within 0.3 % (48 sides, equal area)
        u = tool.uniform
        assert inertia_error(from_pseudo_inertia(H * u.mass / H[3, 3]), u) < 3e-3


def test_min_volume_ellipsoid_recovers_a_known_one():
    rng = np.random.default_rng(1)
    c = np.array([0.05, -0.01, 0.02])
    R = rotations.rotation_vector_to_matrix(np.array([0.3, -0.2, 0.5]))
    axes = np.array([0.12, 0.03, 0.01])
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    surface = c + (u * axes) @ R.T
    inside = c + (u * axes * rng.uniform(0, 0.9, (400, 1))) @ R.T
    centre, A = min_volume_ellipsoid(np.concatenate([surface, inside]))
    A_true = R @ np.diag(axes**-2) @ R.T
    # to the solver's tolerance (1e-9 in log det): the iteration converges, it does not stop
    # at a cap short of the optimum
    np.testing.assert_allclose(centre, c, atol=1e-8 * axes.max())
    np.testing.assert_allclose(A, A_true, rtol=1e-7, atol=1e-7 * np.abs(A_true).max())
    q = np.einsum('ij,jk,ik->i', surface - centre, A, surface - centre)
    assert q.max() <= 1 + 1e-12  # every point enclosed
    # the uniform ellipsoid: tr(Q H) = m (1 - 3/5)
    b = Bounds.ellipsoid(centre, A)
    assert b.margins(np.array(b.interior).reshape(4, 4))[0] == pytest.approx(0.4, rel=1e-12)
    with pytest.raises(PriorError, match='plane'):
        min_volume_ellipsoid(np.c_[rng.normal(size=(10, 2)), np.zeros(10)])


def test_min_volume_ellipsoid_of_a_prism_and_a_box_is_the_closed_form():
    trimesh = pytest.importorskip('trimesh')
    # a regular 256-gon prism (radius r, height h, far from the origin and turned): its
    # vertices touch the ellipsoid all round both rims (an optimum of tied points, where
    # coordinate ascent stalls); minimising a^2 b under r^2 / a^2 + (h/2)^2 / b^2 = 1 gives
    # a^2 = 3 r^2 / 2, b^2 = 3 (h/2)^2
    r, h = 0.015, 0.3
    R = rotations.rotation_vector_to_matrix(np.array([0.4, 0.1, -0.7]))
    offset = np.array([2.0, -1.0, 0.5])
    V = trimesh.creation.cylinder(radius=r, height=h, sections=256).vertices @ R.T + offset
    centre, A = min_volume_ellipsoid(V)
    A_true = R @ np.diag([2 / (3 * r**2), 2 / (3 * r**2), 4 / (3 * h**2)]) @ R.T
    np.testing.assert_allclose(centre, offset, atol=1e-9 * h)
    np.testing.assert_allclose(A, A_true, rtol=1e-7, atol=1e-7 * np.abs(A_true).max())
    # a box's finely tessellated surface: the ellipsoid through its corners, semi-axes
    # sqrt(3) times the half sides
    half = np.array([0.05, 0.1, 0.15])
    V = trimesh.creation.box(extents=2 * half).subdivide_to_size(0.01).vertices
    centre, A = min_volume_ellipsoid(V)
    np.testing.assert_allclose(centre, 0.0, atol=1e-12)
    A_true = np.diag(1 / (3 * half**2))
    np.testing.assert_allclose(A, A_true, rtol=1e-7, atol=1e-7 * A_true.max())


def test_min_volume_ellipsoid_is_that_of_the_convex_hull():
    # only the hull's vertices can touch it: fitted to all points or to the hull's vertices
    # (scipy's qhull, another implementation of what can touch), the same ellipsoid
    spatial = pytest.importorskip('scipy.spatial')
    rng = np.random.default_rng(4)
    clouds = [tool.mesh()[0] for tool in sim.TOOLS]
    clouds.append(rng.normal(size=(3000, 3)) * [0.1, 0.03, 0.01] + [0.2, 0.0, -0.1])
    clouds.append(rng.uniform(-1.0, 1.0, size=(3000, 3)) ** 3)
    for P in clouds:
        hull = P[spatial.ConvexHull(P).vertices]
        c_all, A_all = min_volume_ellipsoid(P)
        c_hull, A_hull = min_volume_ellipsoid(hull)
        scale = np.abs(P).max()
        np.testing.assert_allclose(c_all, c_hull, atol=1e-8 * scale)
        np.testing.assert_allclose(A_all, A_hull, rtol=1e-7, atol=1e-7 * np.abs(A_all).max())


def _open_edges_oracle(F: np.ndarray) -> int:
    # |#(a -> b) - #(b -> a)| summed over all pairs, counted in an n x n table (small n only)
    n = int(F.max()) + 1
    table = np.zeros((n, n), int)
    for a, b in np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]):
        table[a, b] += 1
    return int(np.abs(table - table.T).sum()) // 2


def _cube(corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # a closed unit cube, outward triangles
    V = corner + np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    F = np.array([
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ])  # fmt: skip
    return V, F


def test_open_edges_of_closed_open_and_touching_bodies():
    V, F = _cube(np.zeros(3))
    assert mesh_pseudo_inertia(V, F)[3, 3] == pytest.approx(1.0, rel=1e-12)  # outward
    assert open_edges(F) == 0
    assert open_edges(F[1:]) == 3  # a missing triangle: its three edges
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]  # one triangle the wrong way round: its edges doubled
    assert open_edges(flipped) == _open_edges_oracle(flipped) == 6
    # two cubes that touch along the face x = 1 (a multi-part CAD export): the shared face's
    # triangles, once per body and opposite, cancel; the solid is both cubes
    V2, F2 = _cube(np.array([1.0, 0.0, 0.0]))
    joined = np.concatenate([V, V2])
    F_all = np.concatenate([F, F2 + len(V)])
    V_m, F_m = prior_files.merge_vertices(joined, F_all)
    assert len(V_m) == 12
    assert open_edges(F_m) == _open_edges_oracle(F_m) == 0
    assert mesh_pseudo_inertia(V_m, F_m)[3, 3] == pytest.approx(2.0, rel=1e-12)
    assert open_edges(F_m[:-1]) == 3
    # against the table on every tool's mesh, damaged at random, and on random triangles
    rng = np.random.default_rng(6)
    for tool in sim.TOOLS:
        V, F = tool.mesh()
        assert open_edges(F) == 0
        for _ in range(3):
            damaged = F[rng.permutation(len(F))[: len(F) - rng.integers(1, 6)]]
            k = rng.integers(0, 4)
            damaged[:k] = damaged[:k, ::-1]
            assert open_edges(damaged) == _open_edges_oracle(damaged)
    for _ in range(20):
        F = rng.integers(0, 12, size=(rng.integers(1, 40), 3))
        assert open_edges(F) == _open_edges_oracle(F)


def test_open_edges_and_pseudo_inertia_of_a_large_mesh():
    # 327 680 triangles: the table would need 2.7e10 entries; the sort needs a few arrays of
    # the edges. The icosphere's solid against trimesh's mass properties
    trimesh = pytest.importorskip('trimesh')
    mesh = trimesh.creation.icosphere(7)
    F = np.asarray(mesh.faces)
    assert open_edges(F) == 0
    assert open_edges(F[:-1]) == 3
    H = mesh_pseudo_inertia(mesh.vertices, F)
    p = from_pseudo_inertia(H)
    assert H[3, 3] == pytest.approx(mesh.volume, rel=1e-12)
    np.testing.assert_allclose(p.com, mesh.center_mass, atol=1e-15)
    np.testing.assert_allclose(p.inertia, mesh.moment_inertia, rtol=1e-9, atol=1e-15)


def test_bregman_divergence_and_its_hessian():
    H0 = TOOLS['allen_key'].body.pseudo_inertia
    H = TOOLS['allen_key'].uniform.pseudo_inertia * 1.1
    assert bregman(H0, H0) == pytest.approx(0.0, abs=1e-12)
    assert bregman(H, H0) > 0
    S = np.diag([1.0, 1.0, 1.0, 0.05])  # invariant under the force weighting's congruence
    assert bregman(S @ H @ S, S @ H0 @ S) == pytest.approx(bregman(H, H0), rel=1e-9)
    # Hessian against central differences of D along the ten basis directions
    E = WITH_BIAS.basis[:10]
    h = 1e-4 * np.abs(np.linalg.eigvalsh(H)).min()
    Hess = bregman_hessian(H, WITH_BIAS.basis)
    assert np.abs(Hess[10:]).max() == 0.0  # the bias is untouched
    for a in (0, 3, 9):
        for b in (0, 5, 9):
            fd = (
                bregman(H + h * (E[a] + E[b]), H0) - bregman(H + h * (E[a] - E[b]), H0)
                - bregman(H - h * (E[a] - E[b]), H0) + bregman(H - h * (E[a] + E[b]), H0)
            ) / (4 * h * h)  # fmt: skip
            assert fd == pytest.approx(Hess[a, b], rel=1e-5, abs=1e-6 * np.abs(Hess).max())


def test_wishart_normaliser_against_scipy():
    stats = pytest.importorskip('scipy.stats')
    H0 = TOOLS['mallet'].body.pseudo_inertia
    rng = np.random.default_rng(2)
    for lam in (0.3, 7.0, 250.0):
        nu = 2 * lam + 5  # exp(-lam D) = Wishart(nu, H0 / (2 lam)), mode H0
        for _ in range(3):
            X = rng.normal(size=(4, 4)) * 0.2
            H = H0 + 0.1 * (X @ X.T) * np.abs(H0).max()
            ours = -lam * bregman(H, H0) - log_wishart_normaliser(lam)
            ours -= 2.5 * np.linalg.slogdet(H0)[1]
            ref = stats.wishart(df=nu, scale=H0 / (2 * lam)).logpdf(H)
            assert ours == pytest.approx(ref, rel=1e-10, abs=1e-9)


# ---------------------------------------------------------------------------- solver
def _weighted_sums(tool, seed=1):
    est = Estimator(replace(OFFLINE.estimator))
    rec = tool_recording(tool, seed)
    pre = Identifier(OFFLINE).preprocessor
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    samples = pre.finish()
    est.update(samples.Psi, samples.Gamma, samples.weights)
    est.solve()
    s = est.force_weight
    S = np.diag([1, 1, 1, s])
    return est.sums.weighted(s), S, est


def test_bounded_solve_is_the_constrained_minimum():
    # the problem is convex: no feasible point near the solution has a lower J (400 random
    # feasible perturbations of 1e-3 of H), and the solution is feasible
    tool = TOOLS['mallet']
    sw, S, _ = _weighted_sums(tool, seed=2)
    lo, hi = tool.bounding_box
    Si = np.linalg.inv(S)
    Q = Si @ Bounds.box(lo, hi).Q @ Si
    interior = S @ np.array(Bounds.box(lo, hi).interior).reshape(4, 4) @ S
    u = solve(sw, layout=WITH_BIAS)
    c = consistent_solve(sw, layout=WITH_BIAS, unconstrained=u.Z, terms=Terms(Q, interior))
    assert np.einsum('kij,ij->k', Q, u.H).min() < 0  # the least-squares H left the box
    assert np.einsum('kij,ij->k', Q, c.H).min() >= 0 and np.linalg.eigvalsh(c.H)[0] > 0
    J = sw.J(c.Z)
    rng = np.random.default_rng(3)
    tried = 0
    for _ in range(400):
        D = WITH_BIAS.unpack(rng.normal(size=16))
        Z = c.Z + 1e-3 * np.linalg.norm(c.H) * D / np.linalg.norm(D)
        H = 0.5 * (Z + Z.T)
        if np.einsum('kij,ij->k', Q, H).min() >= 0 and np.linalg.eigvalsh(H)[0] > 0:
            tried += 1
            assert sw.J(Z) >= J - 1e-9 * (J - sw.J(u.Z))
    assert tried > 20


def _cone_minimum(sums, layout, start) -> float:
    """min J s.t. H ⪰ 0 by another method (the oracle of the barrier): J of H = R R^T and the
    bias free, minimised over (R, bias) by L-BFGS-B from ``start``'s H."""
    from scipy.optimize import minimize

    N, b = sums.normal_equations(layout)
    E = layout.basis.reshape(layout.n, 16)
    to_H = E[:10] / np.einsum('ai,ai->a', E[:10], E[:10])[:, None]  # dJ/dH = Σ g_a E_a/<E_a,E_a>

    def f(p):
        R = p[:16].reshape(4, 4)
        x = np.concatenate([layout.pack(R @ R.T)[:10], p[16:]])
        g = N @ x - b
        G = (g[:10] @ to_H).reshape(4, 4)
        grad = np.concatenate([(2.0 * (0.5 * (G + G.T)) @ R).ravel(), g[10:]])
        return 0.5 * x @ N @ x - b @ x + sums.c, grad

    w, V = np.linalg.eigh(0.5 * (start + start.T))
    p = np.concatenate([(V * np.sqrt(np.maximum(w, 1e-12 * w[-1]))).ravel(),
                        layout.pack(start)[10:]])  # fmt: skip
    best = np.inf
    for _ in range(3):  # restarted: L-BFGS-B's own stopping rule is loose on this scale
        res = minimize(f, p, jac=True, method='L-BFGS-B',
                       options={'maxiter': 100000, 'maxfun': 200000, 'ftol': 1e-16,
                                'gtol': 1e-14, 'maxcor': 50})  # fmt: skip
        p, best = res.x, min(best, float(res.fun))
    return best


@pytest.mark.parametrize('accept', ['near', 'any'])
def test_warm_started_cone_solves_reach_the_constrained_minimum(monkeypatch, accept):
    # the needle file (seed 1): the force weight's rounds warm-start each H ≻ 0 solve from
    # the last one's, made in another weighting and so beside this one's central path; every
    # solve must end at min J s.t. H ⪰ 0 (the oracle), to 1e-3 of what the constraint costs.
    # 'any': every warm start taken as near its path (a stall along the cone's edge, as on
    # main, must then be caught and the solve restarted cold)
    import fayet_ros.core.barrier as barrier_module
    import fayet_ros.core.estimator as estimator_module

    if accept == 'any':
        monkeypatch.setattr(barrier_module._Barrier, 'centred', lambda self, x, mu: True)

    solves = []

    def recorded(sums, Z0=None, **options):
        c = consistent_solve(sums, Z0, **options)
        solves.append((sums, options['layout'], c))
        return c

    monkeypatch.setattr(estimator_module, 'consistent_solve', recorded)
    identify(tool_recording(TOOLS['needle_file'], 1), None)
    warm = [s for s in solves if s[2].active][1:]
    assert len(warm) >= 2
    for sums, layout, c in warm:
        J_u, J_c = sums.J(c.Z_unconstrained), sums.J(c.Z)
        J_min = _cone_minimum(sums, layout, c.Z)
        assert J_min <= J_c + 1e-12 * sums.c  # the oracle starts from the barrier's answer
        assert J_c - J_min <= 1e-3 * (J_min - J_u), (J_c, J_min, J_u)


def test_a_solve_warm_from_the_last_windows_path_ends_where_a_cold_one_does():
    # two windows of the needle file (the second 5 samples longer): the second solve starts on the
    # first's central path, at a mu whose point is near its own, and ends at the constrained
    # minimum of its data as a cold solve does (the oracle: L-BFGS-B on H = R R^T)
    samples = preprocess(tool_recording(TOOLS['needle_file'], 1))
    n = len(samples.weights)
    first = sums_of(samples, slice(0, n - 5))
    second = sums_of(samples, slice(0, n))
    c1 = consistent_solve(first)
    assert c1.active and c1.path
    cold = consistent_solve(second)
    warm = consistent_solve(second, c1.Z, path=c1.path)
    assert warm.newton_steps < cold.newton_steps  # it started on the path, below its top
    J_u, J_min = second.J(cold.Z_unconstrained), _cone_minimum(second, INERTIAL, cold.Z)
    for c in (cold, warm):
        assert second.J(c.Z) - J_min <= 1e-4 * (J_min - J_u), (second.J(c.Z), J_min, J_u)
    assert np.linalg.norm(warm.H - cold.H) <= 1e-6 * np.linalg.norm(cold.H)


def test_a_warm_solve_that_takes_its_tested_newton_steps_is_the_one_that_recomputes_them(
    monkeypatch,
):
    # the warm start's tests of centred() keep their Newton steps, which the first step of
    # the centring from a tested point takes: the same iterates as recomputing them
    samples = preprocess(tool_recording(TOOLS['needle_file'], 1))
    n = len(samples.weights)
    first, second = sums_of(samples, slice(0, n - 5)), sums_of(samples, slice(0, n))
    c1 = consistent_solve(first)
    kept = consistent_solve(second, c1.Z, path=c1.path)
    taken = []
    lookup = barrier_module._Barrier.newton_step

    def counted(self, x, mu):
        taken.append((mu, x.tobytes()) in self._tested)
        return lookup(self, x, mu)

    monkeypatch.setattr(barrier_module._Barrier, 'newton_step', counted)
    consistent_solve(second, c1.Z, path=c1.path)
    assert any(taken)  # the solve took a tested step (and the reference below recomputes it)
    monkeypatch.setattr(barrier_module._Barrier, 'centred', _centred_recomputed)
    recomputed = consistent_solve(second, c1.Z, path=c1.path)
    assert np.array_equal(kept.Z, recomputed.Z)
    assert kept.newton_steps == recomputed.newton_steps
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(kept.path, recomputed.path, strict=True))


def _centred_recomputed(self, x, mu):
    # centred() as before the tests kept their steps
    step = self.newton_step(x, mu)
    self.newton_steps -= step is not None
    return step is not None and step[1] <= barrier_module._CENTRED * mu


def test_a_last_centring_held_at_the_eigenvalue_floor_ends_where_its_crawl_would(monkeypatch):
    # the 9 g ruler with its box in 0.5 s windows (bench row 5): the central point of the last
    # mu lies below the eigenvalue floor, and its Newton steps were shortened to 2^-10 ...
    # 2^-40 of themselves there; the centring now ends at the first such step. The reference:
    # every recorded solve again with the crawl let run (to its step limit)
    tool = TOOLS['ruler']
    lo, hi = tool.bounding_box
    prior = Prior(bounds=Bounds.box(lo, hi))
    solves = []

    def recorded(*args, **kwargs):
        c = consistent_solve(*args, **kwargs)
        solves.append((args, kwargs, c))
        return c

    monkeypatch.setattr(estimator_module, 'consistent_solve', recorded)
    monkeypatch.setattr(posterior_module, 'consistent_solve', recorded)
    windowed(tool_recording(tool, 1), prior, window=0.5)
    evaluations = {'now': 0, 'crawl': 0}
    value = barrier_module._Barrier.value
    key = ['now']

    def counted(self, x, mu):
        evaluations[key[0]] += 1
        return value(self, x, mu)

    monkeypatch.setattr(barrier_module._Barrier, 'value', counted)
    for args, kwargs, c in solves:
        if not c.active:
            continue
        sums = args[0]
        key[0] = 'now'
        now = consistent_solve(*args, **kwargs)
        key[0] = 'crawl'
        with monkeypatch.context() as m:
            m.setattr(barrier_module, '_CRAWL', 0.0)
            crawl = consistent_solve(*args, **kwargs)
        assert np.array_equal(now.Z, c.Z)
        assert abs(sums.J(now.Z) - sums.J(crawl.Z)) <= 1e-12 * sums.c
        assert np.linalg.norm(now.H - crawl.H) <= 1e-6 * np.linalg.norm(crawl.H)
    assert evaluations['now'] < 0.8 * evaluations['crawl'], evaluations  # it did crawl


def test_regularised_solve_is_stationary_and_spans_data_to_prior():
    tool = TOOLS['mallet']
    sw, S, est = _weighted_sums(tool)
    H0 = S @ tool.uniform.pseudo_inertia @ S
    u = solve(sw, layout=WITH_BIAS)
    out = {}
    for w in (1e-12 * sw.c, 1e-4 * sw.c, 1e10 * sw.c):
        c = consistent_solve(sw, layout=WITH_BIAS, unconstrained=u.Z, terms=Terms(H0=H0, weight=w))
        H = c.H
        if w > 1e-12 * sw.c:  # (the smallest weight's minimum lies at H's numerical floor)
            # stationarity: grad J + w (H0^-1 - H^-1) = 0 on H, grad J = 0 on the bias
            g = sw.gradient(c.Z, WITH_BIAS)
            g = g + w * (np.linalg.inv(H0) - np.linalg.inv(H))
            # relative to the size of its two terms
            scale = np.linalg.norm(sw.gradient(np.zeros((4, 4)), WITH_BIAS))
            scale += w * np.linalg.norm(np.linalg.inv(H0))
            assert np.linalg.norm(g) <= 1e-7 * scale
        out[w] = c
    # the smallest weight: the data alone under H ≻ 0 (its J, to 1e-3 of what H ≻ 0 costs;
    # along the directions the data leave open J is flat, so H itself may differ)
    c0 = consistent_solve(sw, layout=WITH_BIAS, unconstrained=u.Z)
    small, large = out[1e-12 * sw.c].Z, out[1e10 * sw.c].H
    cost = sw.J(c0.Z) - sw.J(u.Z)
    assert abs(sw.J(small) - sw.J(c0.Z)) <= 1e-3 * cost
    assert np.linalg.norm(large - H0) <= 1e-4 * np.linalg.norm(H0)  # the prior alone


# ---------------------------------------------------------------------------- estimator
def _exact_samples(tool):
    m = sim.stop_and_go(np.random.default_rng(1), rest_time=0.75)
    s = m.sample(np.arange(1001) / 100.0)
    force, torque = sim.inverse_dynamics(tool.body, s, GRAVITY)
    return fayet.psi(s.R, s.R_dd, s.T_dd, GRAVITY), fayet.gamma_body(torque, force)


@pytest.mark.parametrize('name', ['screwdriver', 'mallet'])
def test_noise_free_data_override_a_wrong_prior(name):
    tool = TOOLS[name]
    Psi, Gamma = _exact_samples(tool)
    out = []
    for prior in (None, mesh_prior(tool)):
        est = Estimator(replace(OFFLINE.estimator, prior=prior))
        est.update(Psi, Gamma, np.full(len(Psi), 0.01))
        est.solve()
        out.append(est)
    none, with_prior = out
    assert inertia_error(none.parameters, tool.body) < 1e-8  # exact data
    # the prior is off by > 10 % and moves the estimate by < 1e-6 of it (bar: 0.5 %)
    assert inertia_error(tool.uniform, tool.body) > 0.1
    assert inertia_error(with_prior.parameters, none.parameters) < 1e-6
    assert with_prior.prior_result.auto and with_prior.prior_result.lam is not None


def test_box_keeps_every_estimate_inside_and_lowers_the_error():
    tool = TOOLS['needle_file']
    lo, hi = tool.bounding_box
    prior = Prior(bounds=Bounds.box(lo, hi))
    errs = {'none': [], 'box': []}
    for seed in (1, 2, 3):
        rec = tool_recording(tool, seed)
        for name, p in (('none', None), ('box', prior)):
            e, _ = identify(rec, p)
            errs[name].append(inertia_error(e.parameters, tool.body))
            if p is not None:
                assert p.bounds.satisfied(e.H)
                assert not p.bounds.satisfied(e.H_data)  # the data alone leave the box
    # measured: medians 204 % -> 100 %; bar: 1.4x
    assert np.median(errs['none']) > 1.4 * np.median(errs['box'])


def test_box_holds_where_the_estimate_presses_against_a_thin_slab():
    # the 9 g ruler's 2 mm thickness at 100 Hz, seed 2 (as bench_priors.py): the data push
    # the mass onto the slab's faces, where H is nearly singular; the eigenvalue floor of
    # the published H broke the slab by -3.7e-15 kg m^2 until the solve moved it back inside
    tool = TOOLS['ruler']
    lo, hi = tool.bounding_box
    prior = Prior(bounds=Bounds.box(lo, hi))
    rng = np.random.default_rng(2)
    motion = sim.stop_and_go(rng, rest_time=0.75)
    rec = sim.stop_and_go_experiment(
        rate=100.0, gravity=GRAVITY, wrench_frame='body', noise=FT_NOISE, rng=rng,
        body=tool.body, motion=motion,
    )  # fmt: skip
    e, _ = identify(rec, prior)
    assert prior.bounds.satisfied(e.H), prior.bounds.margins(e.H)


def test_auto_weight_falls_back_on_uninformative_data():
    # a 9 g ruler: the data say nearly nothing of the inertia; its mesh (single material) is
    # right, and the evidence gives it a large weight
    tool = TOOLS['ruler']
    e, est = identify(tool_recording(tool, 1), mesh_prior(tool))
    assert inertia_error(e.parameters, tool.body) < 0.05
    assert inertia_error(from_pseudo_inertia(e.H_data), tool.body) > 0.5
    assert est.prior_result.lam > 1e4
    u = e.uncertainty
    assert u.regularised and u.identified['inertia']
    assert not e.data_only_uncertainty.identified['inertia']


def test_posterior_std_cover_the_truth_where_the_evidence_trusts_the_prior_blindly():
    # the ruler and the brush: the data say little of the inertia and the evidence gives the
    # prior weights of 1e2-1e8; with the weight the σ credit capped (SIGMA_PRIOR_WEIGHT) the
    # ±2σ of m, c and I_G hold the truth (measured 59 of 60); with the evidence's weight
    # they do not (measured 43 of 60)
    iu = np.triu_indices(3)
    inside = {'capped': 0, 'evidence': 0}
    n = 0
    for name in ('ruler', 'brush'):
        tool = TOOLS[name]
        for seed in (1, 2, 3):
            e, est = identify(tool_recording(tool, seed), mesh_prior(tool))
            p, truth = e.parameters, tool.body
            err = np.r_[p.mass - truth.mass, p.com - truth.com, (p.inertia - truth.inertia)[iu]]
            lam = est.prior_result.lam
            P = lam * bregman_hessian(est.H, est.layout.basis)
            blind = uncertainty(
                est.sums, est.scores, est.Z, force_weight=est.force_weight, lag=est.lag,
                prior_precision=P, scores_at=est.Z_data,
            )  # fmt: skip
            for key, u in (('capped', e.uncertainty), ('evidence', blind)):
                std = np.r_[u.std_mass, u.std_com, u.std_inertia[iu]]
                inside[key] += int(np.sum(np.abs(err) <= 2 * std))
            n += err.size
    assert inside['capped'] >= 0.9 * n, inside
    assert inside['evidence'] < 0.8 * n, inside


def windowed(rec: sim.Recording, prior: Prior | None, window: float = 1.0):
    """As the node runs: 1 s windows, each solve warm-started from the last."""
    settings = replace(OFFLINE, estimator=replace(OFFLINE.estimator, prior=prior), window=window)
    ident = Identifier(settings)
    ident.push(
        PoseBatch(rec.pose_stamps, rec.positions, rec.quaternions),
        WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
    )
    return ident.flush(), ident.estimator


def log_evidence(est: Estimator, grid: np.ndarray) -> np.ndarray:
    """The evidence of the prior's weight (M41) at each log10 lam of ``grid``, by brute force
    on the estimator's sums: the solve of J + lam sigma2 D(H || H0) under its bounds (in the
    force weighting of the estimate, each warm-started from the one before), then the
    Laplace evidence -J / sigma2 - lam D - 1/2 log det(N / sigma2 + lam ∇²D) - log Z(lam)."""
    prior, r, layout = est.settings.prior, est.prior_result, est.layout
    assert prior is not None and r is not None and est.result is not None
    s = est.force_weight
    S, Si = np.diag([1.0, 1.0, 1.0, s]), np.diag([1.0, 1.0, 1.0, 1.0 / s])
    sw = est.data.weighted(s)
    N = weighted_normal_equations(est.sums, s, layout)[0]
    Q, interior = np.zeros((0, 4, 4)), None
    if prior.bounds is not None:
        Q = Si @ prior.bounds.Q @ Si
        interior = S @ np.array(prior.bounds.interior).reshape(4, 4) @ S
    out, Z0 = [], None
    for g in grid:
        lam = 10.0**g
        terms = Terms(Q, interior, S @ r.H0 @ S, lam * r.sigma2)
        c = consistent_solve(sw, Z0, layout=layout, settings=est.settings.solver,
                             unconstrained=S @ est.result.Z @ S, terms=terms)  # fmt: skip
        Z0 = c.Z
        H = Si @ c.H @ Si
        A = N / r.sigma2 + lam * bregman_hessian(H, layout.basis)
        out.append(
            -sw.J(c.Z) / r.sigma2 - lam * bregman(H, r.H0) - 0.5 * np.linalg.slogdet(A)[1]
            - log_wishart_normaliser(lam)
        )  # fmt: skip
    return np.array(out)


def evidence_maximum(est: Estimator, *, fine: bool = True) -> tuple[float, float]:
    """(log10 lam, log evidence) of the maximum over the weights the estimator may choose
    (1e-2 .. 1e8): every half decade, then (``fine``) every 0.02 decade within half a decade
    of the best."""
    coarse = np.arange(-2.0, 8.0 + 1e-9, 0.5)
    values = log_evidence(est, coarse)
    best = int(np.argmax(values))
    if not fine:
        return float(coarse[best]), float(values[best])
    grid = np.arange(max(coarse[best] - 0.5, -2.0), min(coarse[best] + 0.5, 8.0) + 1e-9, 0.02)
    values = log_evidence(est, grid)
    return float(grid[int(np.argmax(values))]), float(values.max())


# The evidence-chosen weight must be the evidence's maximum to within what the evidence can
# tell apart: a difference of its logarithm below 1 is "not worth more than a bare mention"
# (Kass and Raftery); half of that
EVIDENCE_TOLERANCE = 0.5


def test_the_evidence_weight_is_the_brute_force_maximum():
    # the mallet: the data inform the inertia, the maximum is inside the grid (near 60)
    tool = TOOLS['mallet']
    _, est = identify(tool_recording(tool, 1), mesh_prior(tool))
    r = est.prior_result
    assert r is not None and r.auto and r.lam is not None
    # the brute force computes the estimator's evidence (at the weight it chose)
    (at_lam,) = log_evidence(est, np.array([np.log10(r.lam)]))
    assert at_lam == pytest.approx(r.log_evidence, abs=1e-3)
    g_best, best = evidence_maximum(est)
    assert -2.0 < g_best < 8.0, g_best
    assert r.log_evidence >= best - EVIDENCE_TOLERANCE, (
        np.log10(r.lam),
        g_best,
        r.log_evidence,
        best,
    )


def test_the_node_finds_the_weights_a_cold_solve_finds_after_a_start_at_rest():
    # stop-and-go starts with 1 s at rest: the first window's forces are fitted exactly, the
    # force weight went to its clip (1e4 m) and stayed there; the thin ruler's estimate at
    # the eigenvalue floor stopped every warm Newton step, and the prior's weight walked to
    # the bottom of its grid (1e-2, where a cold search finds 1e8). Both weights are the ones
    # of least variance and of most evidence on the same sums (the ruler's evidence is flat
    # above 1e5, 32 below its maximum at 1e-2: the half-decade grid tells them apart).
    tool = TOOLS['ruler']
    rec = tool_recording(tool, 1)
    _, cold = identify(rec, mesh_prior(tool))
    e, warm = windowed(rec, mesh_prior(tool))
    assert abs(np.log(warm.force_weight / cold.force_weight)) < 0.02
    for est in (cold, warm):
        r = est.prior_result
        assert r is not None and r.lam is not None
        _, best = evidence_maximum(est, fine=False)
        assert r.log_evidence >= best - EVIDENCE_TOLERANCE, (r.lam, r.log_evidence, best)
    assert inertia_error(e.parameters, tool.body) < 0.05


def test_a_start_at_rest_takes_the_noise_scale_of_its_residual():
    # the first window at rest: the thin ruler's data-only H grows along the second moments
    # the data do not see until the eigenvalue floor, where J's torque part cancels below 0;
    # the noise scale from the residual fell to 1e-300 c and the evidence's A overflowed
    tool = TOOLS['ruler']
    rec = tool_recording(tool, 1)
    settings = replace(OFFLINE, estimator=replace(OFFLINE.estimator, prior=mesh_prior(tool)))
    ident = Identifier(replace(settings, window=1.0))
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)
        estimates = ident.push(
            PoseBatch(rec.pose_stamps, rec.positions, rec.quaternions),
            WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
        )
    residual = [e.prior.sigma2 for e in estimates if e.prior and e.prior.noise_from == 'residual']
    assert len(residual) >= 2  # the first windows have too few blocks for the sandwich
    assert np.all(np.isfinite(residual)) and min(residual) > 0.1 * max(residual), residual


# ---------------------------------------------------------------------------- command line
@pytest.fixture(scope='module')
def tool_bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp('priors')
    tool = TOOLS['mallet']
    write_recording(tool_recording(tool, 1), str(folder / 'bag'))
    prior_files.write_mesh(str(folder / 'mallet.stl'), *tool.mesh())
    (folder / 'garbage.stl').write_bytes(b'\x00\x01 not a mesh at all' * 3)
    V, F = tool.mesh()
    prior_files.write_mesh(str(folder / 'open.stl'), V, F[:-3])
    H = tool.body.pseudo_inertia
    H[3, 3] = -1.0
    (folder / 'bad.json').write_text(json.dumps({'pseudo_inertia': H.tolist()}))
    return folder, tool


def test_identify_with_box_and_mesh_prior(tool_bag):
    folder, tool = tool_bag
    lo, hi = tool.bounding_box
    box = [f'{v:.6f}' for v in (*lo, *hi)]
    proc = run_cli('fayet_identify', str(folder / 'bag'), '--json', '--bounding-box', *box,
                   '--prior', str(folder / 'mallet.stl'))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    p = out['prior']
    assert p['bounds']['satisfied'] is True and len(p['bounds']['margins']) == 3
    assert p['body']['kind'] == 'mesh' and p['body']['scaled_to_mass'] is True
    assert p['body']['mass'] == pytest.approx(out['mass'], rel=1e-2)  # scaled to the data's
    assert p['weight']['mode'] == 'auto' and p['weight']['lambda'] > 0
    assert set(p['moved']) == {'from_data_only', 'from_prior', 'data_only_from_prior'}
    assert p['data_only']['std']['mass'] > 0 and 'posterior' in p['std']
    assert out['std']['inertia'] is not None
    assert p['moved']['from_data_only']['distance'] > 0  # the box and the prior moved it
    table = run_cli('fayet_identify', str(folder / 'bag'), '--prior', str(folder / 'mallet.stl'))
    assert table.returncode == 0 and 'prior body    mesh' in table.stdout


@pytest.mark.parametrize(
    ('options', 'status', 'message'),
    [  # 2: what the command line alone shows wrong; 1: the files
        (('--bounding-box', '0', '0', '0', '-1', '1', '1'), 2, 'min < max'),
        (('--prior', 'garbage.stl'), 1, 'no triangles'),
        (('--prior', 'open.stl'), 1, 'not a closed'),
        (('--prior', 'bad.json'), 1, 'positive definite'),
        (('--prior', 'mallet.stl', '--prior-weight', '-1'), 2, 'prior weight'),
        (('--prior-weight', '2'), 2, 'weight alone'),
        (('--shape', 'missing.ply'), 1, 'no such file'),
    ],
)
def test_bad_priors_are_one_line_errors(tool_bag, options, status, message):
    folder, _ = tool_bag
    options = tuple(str(folder / o) if o.endswith(('.stl', '.json', '.ply')) else o
                    for o in options)  # fmt: skip
    proc = run_cli('fayet_identify', str(folder / 'bag'), *options)
    assert proc.returncode == status, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and message in lines[0]


@pytest.fixture(scope='module')
def big_mesh(tmp_path_factory):
    """An icosphere of 163 842 vertices (327 680 triangles, binary STL, 16 MB) of radius
    0.2 m about the payload: a CAD export's size."""
    trimesh = pytest.importorskip('trimesh')
    path = tmp_path_factory.mktemp('big') / 'sphere.stl'
    mesh = trimesh.creation.icosphere(7, radius=0.2)
    mesh.apply_translation([0.0, 0.0, 0.05])
    mesh.export(path)
    return path, len(mesh.vertices)


def test_a_mesh_of_100k_vertices_as_shape_and_prior(big_mesh):
    path, vertices = big_mesh
    assert vertices > 100_000
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--json',
                   '--shape', str(path), '--prior', str(path))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    p = out['prior']
    assert p['bounds']['satisfied'] is True and f'{vertices} points' in p['bounds']['source']
    assert p['body']['kind'] == 'mesh' and p['body']['mass'] == pytest.approx(out['mass'])
    # a sphere is a wrong prior for the payload's inertia; the data outweigh it
    assert out['error']['mass_rel'] < 1e-3 and out['error']['com_m'] < 1e-3
    # the uniform ball's pseudo-inertia: K = m r^2 / 5 about its centre
    H = np.array(p['body']['pseudo_inertia'])
    c = H[:3, 3] / H[3, 3]
    K = H[:3, :3] / H[3, 3] - np.outer(c, c)
    np.testing.assert_allclose(c, [0.0, 0.0, 0.05], atol=1e-9)
    np.testing.assert_allclose(K, np.eye(3) * 0.2**2 / 5, rtol=1e-3, atol=1e-12)


def _one_error_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), text
    return lines[0]


def test_out_of_memory_is_one_error_line(tool_bag, monkeypatch, capsys):
    # (the allocation failing is simulated: the mapping of MemoryError is what is tested)
    trimesh = pytest.importorskip('trimesh')
    from fayet_ros import bag, console
    from fayet_ros.cli import identify as cli

    folder, _ = tool_bag

    def no_memory(*args, **kwargs):
        raise MemoryError('Unable to allocate 25.0 GiB for an array with shape (3364000000,)')

    mesh = str(folder / 'mallet.stl')
    with monkeypatch.context() as m:  # a mesh: the file named, also for the node's parameters
        m.setattr(trimesh, 'load', no_memory)
        assert cli.identify_main([str(folder / 'bag'), '--prior', mesh]) == 1
        line = _one_error_line(capsys.readouterr().err)
        assert mesh in line and 'too large' in line and '25.0 GiB' in line
        values = {name: default for name, (default, _) in PARAMETERS.items()}
        with pytest.raises(PriorError, match='too large'):
            settings_from({**values, 'shape_file': mesh})
    with monkeypatch.context() as m:  # a bag
        m.setattr(bag.Bag, 'iter_chunks', no_memory)
        assert cli.identify_main([str(folder / 'bag')]) == 1
        line = _one_error_line(capsys.readouterr().err)
        assert 'out of memory' in line and '25.0 GiB' in line
    with monkeypatch.context() as m:  # anything else a console script reads
        from fayet_ros.cli import simulate

        m.setattr(simulate, 'simulate_main', no_memory)
        assert console.simulate() == 1
        assert 'out of memory' in _one_error_line(capsys.readouterr().err)


def test_node_parameters_make_the_prior(tool_bag):
    folder, tool = tool_bag
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    pipeline, _ = settings_from(values)
    assert pipeline.estimator.prior is None  # six zeros: no box
    lo, hi = tool.bounding_box
    values.update(bounding_box=[*lo, *hi], shape_file=str(folder / 'mallet.stl'),
                  prior_file=str(folder / 'mallet.stl'), prior_weight=3)  # fmt: skip
    changed, _ = settings_from(values)
    prior = changed.estimator.prior
    assert prior.bounds.names == ('x slab', 'y slab', 'z slab') * 2 + ('ellipsoid',)
    assert prior.body.kind == 'mesh' and prior.weight == 3.0
    assert not pipeline.restarts(changed)  # a prior restarts nothing but the solve
    with pytest.raises(ValueError, match='min < max'):
        settings_from({**values, 'bounding_box': [0, 0, 0, -1, 1, 1]})
