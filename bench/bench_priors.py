"""Priors on light, slender and multi-material tools (docs/method.md §3.14): figures.

Each tool of :data:`fayet_ros.sim.tools.TOOLS` (boxes and cylinders of per-part densities;
the multi-material ones make a uniform-density prior wrong by 14-29 %) is held by an F/T
sensor (body-frame wrench, its offset estimated) under a stop-and-go program of 4 moves
(10 s at 100 Hz: 1 s at rest, then moves of 1.5 s each followed by 0.75 s at rest), wrench
noise 0.2 N / 0.01 N m, exact poses (the accelerations still by finite differences of the
sampled poses), several seeds. Each recording goes through the pipeline of
``fayet_identify`` (offline settings) with:

- none: the data alone (H ≻ 0)
- box: ``--bounding-box`` the tool's axis-aligned box
- prior: ``--prior`` the tool's mesh at uniform density (scaled to the identified mass),
  ``--prior-weight auto``; "prior alone" is that mesh body at the identified mass

against the truth (inertia about the COM, relative Frobenius error) and against the
Cramér–Rao bound of the unconstrained problem: the inverse of the Fisher information
``Σ_k Y_k^T W Y_k`` of the 16 unknowns (ten of H and the six of the offset), Y_k the
regressor of sample k at the exact kinematics, ``W = diag(1/σ_M², 1/σ_F²)`` per sample;
its "median inertia error" is the median over 4000 draws ``x ~ N(x_true, F^-1)`` of the
relative Frobenius error of I_G(x). Also: noise-free recordings (the change the prior
makes), coverage of ±2σ (the ten coordinates of H and m, c, I_G entries), and the solve
time of a warm window as the node makes it.

Prints figures; asserts nothing. ``python bench/bench_priors.py [--seeds N]``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fayet_ros import sim  # noqa: E402
from fayet_ros.core import fayet  # noqa: E402
from fayet_ros.core.inertia import InertialParameters  # noqa: E402
from fayet_ros.core.layout import WITH_BIAS  # noqa: E402
from fayet_ros.core.priors import Prior  # noqa: E402
from fayet_ros.pipeline.identifier import Identifier  # noqa: E402
from fayet_ros.pipeline.offline import OFFLINE  # noqa: E402
from fayet_ros.pipeline.prior_files import build_prior, write_mesh  # noqa: E402
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch  # noqa: E402

GRAVITY = (0.0, 0.0, -9.81)
NOISE = sim.Noise(force=0.2, torque=0.01)
RATE = 100.0


def motion(rng: np.random.Generator) -> sim.StopAndGo:
    return sim.stop_and_go(rng, rest_time=0.75)  # 1 + 4 x (1.5 + 0.75) = 10 s


def recording(tool: sim.Tool, seed: int, noise: sim.Noise) -> sim.Recording:
    rng = np.random.default_rng(seed)
    return sim.stop_and_go_experiment(
        rate=RATE, gravity=GRAVITY, wrench_frame='body', noise=noise, rng=rng,
        body=tool.body, motion=motion(rng),
    )  # fmt: skip


def identify(rec: sim.Recording, prior: Prior | None, window: float | None = None):
    settings = replace(OFFLINE, estimator=replace(OFFLINE.estimator, prior=prior), window=window)
    ident = Identifier(settings)
    batches = (
        PoseBatch(rec.pose_stamps, rec.positions, rec.quaternions),
        WrenchBatch(rec.wrench_stamps, rec.forces, rec.torques),
    )
    windows = ident.push(*batches)
    final = ident.flush(cold=window is None)
    return final, ident, windows


def inertia_error(p: InertialParameters | None, truth: InertialParameters) -> float:
    if p is None:
        return float('nan')
    return float(np.linalg.norm(p.inertia - truth.inertia) / np.linalg.norm(truth.inertia))


def crb_median(tool: sim.Tool, seed: int, draws: int = 4000) -> float:
    """Median relative inertia error of the unconstrained problem's Cramér–Rao bound."""
    rng = np.random.default_rng(seed)
    m = motion(rng)
    t = np.arange(int(round(m.duration * RATE)) + 1) / RATE
    s = m.sample(t)
    Y = fayet.regressor(fayet.psi(s.R, s.R_dd, s.T_dd, GRAVITY), WITH_BIAS)  # (k, 6, 16)
    w = np.r_[np.full(3, NOISE.torque**-2), np.full(3, NOISE.force**-2)]
    F = np.einsum('kia,i,kib->ab', Y, w, Y)
    cov = np.linalg.inv(F)
    truth = tool.body
    x0 = WITH_BIAS.pack(truth.pseudo_inertia)
    x = rng.multivariate_normal(x0, cov, size=draws, method='eigh')
    errs = []
    for xi in x:
        H = WITH_BIAS.unpack(xi)
        H = 0.5 * (H + H.T)
        if H[3, 3] > 0:
            errs.append(inertia_error(InertialParameters.from_pseudo_inertia(H), truth))
    return float(np.median(errs))


def exact_change(tool: sim.Tool, prior: Prior | None) -> tuple[float, float]:
    """Noise-free samples with the simulator's exact derivatives (no finite differences): the
    data-only error and how much the prior changes the estimate (relative inertia)."""
    from fayet_ros.core.estimator import Estimator

    m = motion(np.random.default_rng(1))
    s = m.sample(np.arange(int(round(m.duration * RATE)) + 1) / RATE)
    force, torque = sim.inverse_dynamics(tool.body, s, GRAVITY)
    Psi, Gamma = fayet.psi(s.R, s.R_dd, s.T_dd, GRAVITY), fayet.gamma_body(torque, force)
    out = []
    for p in (None, prior):
        est = Estimator(replace(OFFLINE.estimator, prior=p))
        est.update(Psi, Gamma, np.full(len(Psi), 1.0 / RATE))
        est.solve()
        out.append(est.parameters)
    return inertia_error(out[0], tool.body), inertia_error(out[1], out[0])


def coverage(est, truth: InertialParameters) -> tuple[int, int]:
    """(inside ±2σ, count) over m, c, the upper triangle of I_G."""
    u, p = est.uncertainty, est.parameters
    if u is None or p is None or not u.known:
        return 0, 0
    iu = np.triu_indices(3)
    err = np.r_[p.mass - truth.mass, p.com - truth.com, (p.inertia - truth.inertia)[iu]]
    std = np.r_[u.std_mass, u.std_com, u.std_inertia[iu]]
    return int(np.sum(np.abs(err) <= 2 * std)), err.size


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--seeds', type=int, default=6)
    args = parser.parse_args()
    seeds = range(1, args.seeds + 1)
    rows = []
    cover = {'none': [0, 0], 'prior': [0, 0]}
    satisfied = [0, 0]
    times = []
    exact_rows: list[tuple[float, float]] = []
    print(
        f'# priors: {len(sim.TOOLS)} tools x {len(seeds)} seeds, stop-and-go 10 s at '
        f'100 Hz, wrench noise {NOISE.force} N / {NOISE.torque} N m, offset estimated'
    )
    print(
        f'{"tool":12s} {"mass":>7s} {"prior":>6s} | {"CRB":>6s} {"none":>7s} {"box":>7s} '
        f'{"prior":>7s} {"alone":>7s} | {"lambda":>8s} {"free":>7s}   (median inertia error)'
    )
    with tempfile.TemporaryDirectory() as tmp:
        for tool in sim.TOOLS:
            mesh = str(Path(tmp) / f'{tool.name}.stl')
            write_mesh(mesh, *tool.mesh())
            lo, hi = tool.bounding_box
            box = build_prior(bounding_box=[*lo, *hi])
            body = build_prior(prior_file=mesh)
            truth = tool.body
            uniform_error = inertia_error(tool.uniform, truth)
            e = {k: [] for k in ('crb', 'none', 'box', 'prior', 'alone')}
            lams = []
            for seed in seeds:
                rec = recording(tool, seed, NOISE)
                none, _, _ = identify(rec, None)
                boxed, _, _ = identify(rec, box)
                with_prior, _, _ = identify(rec, body)
                e['crb'].append(crb_median(tool, seed))
                e['none'].append(inertia_error(none.parameters, truth))
                e['box'].append(inertia_error(boxed.parameters, truth))
                e['prior'].append(inertia_error(with_prior.parameters, truth))
                r = with_prior.prior
                alone = InertialParameters.from_pseudo_inertia(r.H0)
                e['alone'].append(inertia_error(alone, truth))
                lams.append(r.lam)
                assert box is not None and box.bounds is not None
                satisfied[0] += box.bounds.satisfied(boxed.H)
                satisfied[1] += 1
                for name, est in (('none', none), ('prior', with_prior)):
                    inside, n = coverage(est, truth)
                    cover[name][0] += inside
                    cover[name][1] += n
            # noise-free: how much the prior moves the estimate (the data win)
            free = recording(tool, 1, sim.Noise())
            f_none, _, _ = identify(free, None)
            f_prior, _, _ = identify(free, body)
            change = inertia_error(f_prior.parameters, f_none.parameters)
            exact = exact_change(tool, body)
            exact_rows.append(exact)
            # the node: windows of 1 s, warm-started; the solve time of the last windows
            _, _, windows = identify(recording(tool, 1, NOISE), body, window=1.0)
            times += [w.solve_seconds * 1e3 for w in windows[-4:]]
            med = {k: statistics.median(v) for k, v in e.items()}
            rows.append((tool, uniform_error, med))
            print(
                f'{tool.name:12s} {1e3 * truth.mass:5.1f} g {100 * uniform_error:5.1f}% | '
                + ' '.join(
                    f'{100 * med[k]:6.1f}%' for k in ('crb', 'none', 'box', 'prior', 'alone')
                )
                + f' | {statistics.median(lams):8.3g} {100 * change:6.3f}%',
                flush=True,
            )
    single = [r for r in rows if r[1] < 0.01]
    multi = [r for r in rows if r[1] > 0.10]
    print()
    for label, group in (
        ('single-material', single),
        ('multi-material (prior off > 10 %)', multi),
        ('all', rows),
    ):
        med = {
            k: statistics.median(r[2][k] for r in group)
            for k in ('crb', 'none', 'box', 'prior', 'alone')
        }
        print(
            f'{label:34s} median over tools: CRB {100 * med["crb"]:.1f} %, none '
            f'{100 * med["none"]:.1f} %, box {100 * med["box"]:.1f} % '
            f'({med["none"] / med["box"]:.2f}x lower), prior {100 * med["prior"]:.1f} %, '
            f'prior alone {100 * med["alone"]:.1f} %'
        )
    print(
        'noise-free, exact derivatives: data-only error up to '
        f'{100 * max(e for e, _ in exact_rows):.2g} %, the prior changes the estimate by at '
        f'most {100 * max(c for _, c in exact_rows):.2g} %'
    )
    better = sum(r[2]['prior'] < min(r[2]['none'], r[2]['alone']) for r in multi)
    print(f'multi-material tools where prior+data beats both: {better} of {len(multi)}')
    print(f'box conditions satisfied: {satisfied[0]} of {satisfied[1]} estimates')
    for name, (inside, n) in cover.items():
        print(
            f'coverage of ±2σ ({name}): {100 * inside / max(n, 1):.1f} % of {n} '
            '(m, c, I_G entries)'
        )
    print(
        f'node (1 s windows, warm) solve with the prior: median {statistics.median(times):.1f} '
        f'ms, max {max(times):.1f} ms (target < 50 ms)'
    )
    return 0


if __name__ == '__main__':
    t0 = time.perf_counter()
    code = main()
    print(f'({time.perf_counter() - t0:.0f} s)')
    sys.exit(code)
