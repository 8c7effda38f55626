"""The estimator: running sums plus the current estimate, re-solved by warm-started conjugate
gradients (docs/method.md §3.5-§3.12).

Symbols: ``Z = H + K`` the unknowns of a :class:`~fayet_ros.core.layout.Layout` (H the Fayet
matrix, K the sensor bias as a wrench matrix, zero when not estimated); the samples
``Psi, Gamma`` (n, 4, 4) and weights ``w`` (n,) [s] of :mod:`fayet_ros.preprocess.preprocessor`;
the sums of :mod:`fayet_ros.core.sums`; the solvers of :mod:`fayet_ros.core.solvers`.

Each solve minimises the force-weighted J (:meth:`fayet_ros.core.sums.FayetSums.weighted`) with
the weight ``s = σ_torque / σ_force`` estimated from the residuals (the weighting of least
variance), warm-started from the last estimate, and, if configured, under H ≻ 0.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core import state
from fayet_ros.core.barrier import ConstrainedResult, consistent_solve
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.ladder import Blocks, accumulate, in_use, prune
from fayet_ros.core.layout import Layout
from fayet_ros.core.posterior import PriorProblem, PriorResult
from fayet_ros.core.priors import (
    SIGMA_PRIOR_WEIGHT,
    Prior,
    bregman_hessian,
)
from fayet_ros.core.solvers import CGResult, SolverSettings, solve, solve_with_lag
from fayet_ros.core.sums import FayetSums, SampleRows, weight_matrix
from fayet_ros.core.uncertainty import (
    ScoreSums,
    Uncertainty,
    uncertainty,
    weighted_normal_equations,
)

__all__ = ['EstimatorSettings', 'Estimator']

# The force weight is re-estimated and J re-solved while it moves by more than this (log
# ratio), at most _WEIGHT_ROUNDS times per solve: converged this far, the estimate does not
# depend on where the weight started (a warm node and a cold offline solve agree)
_WEIGHT_TOLERANCE = 0.01
_WEIGHT_ROUNDS = 6
_WEIGHT_RANGE = (1e-4, 1e4)  # m: clip of the estimated force weight
_SEARCH_GROWTH = 1.5  # the whole grid of lam is searched again when the data grew by this factor


@dataclass(frozen=True)
class EstimatorSettings:
    """How the estimate is made from the sums.

    - ``solver``: CG stopping rule
    - ``half_life`` [s of data]: exponential forgetting of old data for slowly changing
      payloads or a drifting bias (0 = off, every sample counts the same)
    - ``force_weight`` [m]: weight of the force residual against the torque residual
      (:meth:`FayetSums.weighted`); 1 is the paper's J; None (default) estimates it from the
      residuals as ``σ_torque / σ_force``, the weighting of least variance
    - ``consistent``: constrain the estimate to H ≻ 0
      (:func:`fayet_ros.core.barrier.consistent_solve`)
    - ``block`` [s of data]: the longest block of the uncertainty estimate
      (:mod:`fayet_ros.core.uncertainty`); blocks of ``block / 2``, ``block / 4`` ... down to
      ``min_block`` are kept too, and the covariance rests on the longest that gives at least
      ``blocks_per_unknown`` blocks per unknown (a short recording gets its standard
      deviations from short blocks, a long one from long blocks)
    - ``min_block`` [s of data]: the shortest block, never shorter than the correlation time
      of the filtered noise (about 1 / cutoff: the pipeline sets it)
    - ``bias``: estimate the sensor's constant bias jointly with H (:mod:`fayet_ros.core.layout`)
    - ``lag``: estimate the wrench's clock offset jointly (docs/method.md §3.15): the stamps
      of the wrench are ``lag`` seconds late against the poses' (at most ``max_lag``)
    - ``prior``: what is known of the body besides the data (:class:`fayet_ros.core.priors.Prior`:
      a bounding region, a prior body and its weight); None: the data alone
    """

    solver: SolverSettings = SolverSettings()
    half_life: float = 0.0
    force_weight: float | None = None
    consistent: bool = True
    block: float = 1.0
    min_block: float = 0.25
    blocks_per_unknown: int = 2
    bias: bool = False
    lag: bool = False
    max_lag: float = 0.05
    prior: Prior | None = None

    def __post_init__(self) -> None:
        if not (self.half_life >= 0 and np.isfinite(self.half_life)):
            raise ValueError(f'Expected half_life >= 0 s, got {self.half_life}.')
        if self.force_weight is not None and not (
            np.isfinite(self.force_weight) and self.force_weight > 0
        ):
            raise ValueError(f'Expected force_weight > 0 or None, got {self.force_weight}.')
        if not (self.block > 0 and np.isfinite(self.block)):
            raise ValueError(f'Expected block > 0 s, got {self.block}.')
        if not (0 < self.min_block <= self.block):
            raise ValueError(
                f'Expected 0 < min_block <= block ({self.block} s), got {self.min_block} s.'
            )
        if self.blocks_per_unknown < 1:
            raise ValueError(f'Expected blocks_per_unknown >= 1, got {self.blocks_per_unknown}.')

    @property
    def layout(self) -> Layout:
        return Layout(bias=self.bias)

    @property
    def block_lengths(self) -> tuple[float, ...]:
        """The block lengths kept for the uncertainty, longest first: block, block/2, ...,
        down to min_block (at least one)."""
        lengths = [self.block]
        while lengths[-1] / 2 >= self.min_block * (1 - 1e-9):
            lengths.append(lengths[-1] / 2)
        return tuple(lengths)


class Estimator:
    """Running sums plus the current estimate, re-solved by warm-started CG.

    State in the open: ``sums`` (:class:`FayetSums`), ``scores`` (the block scores the
    uncertainty rests on now, one of ``ladder``: a :class:`ScoreSums` per block length),
    ``Z`` (the current estimate, None before the first solve; ``H`` and ``bias`` are its
    parts), ``result`` (the last :class:`CGResult`, of the unconstrained problem),
    ``constrained`` (the last :class:`ConstrainedResult`, of the data alone under H ≻ 0),
    ``force_weight`` (in use), ``Z_data`` (the data-only estimate, that of ``constrained``:
    with a prior ``Z`` differs from it), ``prior_result`` (the last :class:`PriorResult`,
    None without a prior); changed only by :meth:`update`, :meth:`merge`, :meth:`solve`,
    :meth:`load` (or :meth:`load_arrays`) and :meth:`reset`.
    """

    def __init__(self, settings: EstimatorSettings = EstimatorSettings()) -> None:
        self.settings = settings
        self.reset()

    @property
    def layout(self) -> Layout:
        return self.settings.layout

    def reset(self) -> None:
        """Forget all data and the estimate (e.g. a new payload)."""
        self.sums = FayetSums()
        self.ladder = [
            Blocks(length, ScoreSums(self.layout)) for length in self.settings.block_lengths
        ]
        self._drop_estimate()

    def _drop_estimate(self) -> None:
        """No estimate: the next solve starts cold (a reset, a merge)."""
        self.Z: NDArray[np.float64] | None = None
        self.lag = 0.0  # the wrench's clock offset [s] (settings.lag), 0 until estimated
        self.lag_information = 0.0
        self._Z1: NDArray[np.float64] | None = None  # the response of Z to the lag
        self.result: CGResult | None = None
        self.constrained: ConstrainedResult | None = None
        self.Z_data: NDArray[np.float64] | None = None
        self.prior_result: PriorResult | None = None
        self._prior_of_last: Prior | None = None
        self._searched_at = 0.0  # s of data at the last search of the whole grid of lam
        self._solved_weight = 1.0
        fw = self.settings.force_weight
        self.force_weight = 1.0 if fw is None else float(fw)

    def update(
        self,
        Psi: ArrayLike,
        Gamma: ArrayLike,
        weights: ArrayLike,
        dGamma: ArrayLike | None = None,
    ) -> None:
        """Add samples (see :meth:`FayetSums.add`), forgetting old data first if configured."""
        rows = SampleRows(Psi, Gamma, weights, dGamma)
        w = rows.w
        if self.settings.half_life > 0 and w.size:
            # old integrals decay by 2^(-Δ/half_life) over the Δ seconds of new data
            f = 0.5 ** (float(w.sum()) / self.settings.half_life)
            self.sums = self.sums.scaled(f)
            for level in self.ladder:
                level.scaled(f)
        # the samples cut into blocks of the shortest length; each piece's sums go into the
        # whole and into the block being filled at every length (summed once, merged)
        shortest = self._prune()
        start, sums = 0, None  # the first piece merged (a new object), the others in place
        while start < w.size:
            room = shortest.length - shortest.current.duration
            cum = np.cumsum(w[start:])
            n = int(np.searchsorted(cum, room - 1e-12, 'left')) + 1
            stop = min(start + n, w.size)
            piece = FayetSums()
            piece.add_rows(rows, start, stop)
            sums = self.sums.merge(piece) if sums is None else accumulate(sums, piece)
            start = stop
            for level in self.ladder:
                accumulate(level.current, piece)
                if level.current.duration >= level.length - 1e-12:
                    level.scores.close_block(level.current)
                    level.current = FayetSums()
            shortest = self._prune()
        self.sums = self.sums if sums is None else sums

    def _prune(self) -> Blocks:
        """Drop the block lengths shorter than one with enough blocks; the shortest left."""
        return prune(self.ladder, self.settings.blocks_per_unknown * self.layout.n)

    def merge(self, other: Estimator) -> None:
        """Add the data of ``other``, a separate recording of the same body (e.g. another bag
        of a fleet's payload): the running sums add exactly (:meth:`FayetSums.merge`); at each
        block length the uncertainty's closed blocks add, with no lag-1 term between the two
        recordings (:meth:`ScoreSums.merge`); the block each was filling stays out of the
        scores, as the end of a recording leaves its last part-block out of its own
        uncertainty, and new blocks start. A block length that one of them no longer keeps
        (a longer one had enough blocks there) goes: the merge has enough at the longer one
        too. The estimate is dropped and the force weight starts over, so that the next
        :meth:`solve` is cold and depends on the merged sums alone; the merged sums depend on
        the order of the merges only through rounding. Forgetting is not applied across a
        merge; the wrench's clock offset, if estimated, is one for the merged data (each
        recording's sums are at its own corrected stamps). Raises ``ValueError`` for another
        layout of the unknowns or other blocks."""
        if other.layout != self.layout:
            raise ValueError(
                f'Expected an estimator of {self.layout.n} unknowns, got {other.layout.n} '
                '(one estimates the sensor bias, the other not).'
            )
        mine = [level.length for level in self.ladder]
        theirs = [level.length for level in other.ladder]
        common = min(len(mine), len(theirs))
        if mine[:common] != theirs[:common]:
            raise ValueError(f'Expected blocks of {mine} s, got {theirs} s.')
        self.sums = self.sums.merge(other.sums)
        self.ladder = [
            Blocks(a.length, a.scores.merge(b.scores))
            for a, b in zip(self.ladder[:common], other.ladder[:common], strict=True)
        ]
        self._prune()
        self._drop_estimate()

    def solve(self) -> CGResult:
        """Re-solve by CG, warm-started from the current estimate; then, if configured,
        re-estimate the force weight from the residuals (re-solving while it moves by more
        than 1 %, at most 6 times) and enforce H ≻ 0; then, with a prior, solve with it
        (:meth:`_solve_prior`) in the last weighting."""
        lo, hi = _WEIGHT_RANGE
        if self.settings.force_weight is None and not lo < self.force_weight < hi:
            # a weight at its clip is a false fixed point: the force residual fitted exactly
            # (a start at rest: mass and bias explain every force sample) sends it to 1e4 m,
            # and at 1e4 m the forces are fitted exactly again: start from 1 m, as a cold
            # solve does
            self.force_weight = 1.0
        for _ in range(_WEIGHT_ROUNDS):
            s = self.force_weight
            result = self._solve_weighted(s)
            if self.settings.force_weight is not None:
                break
            self._update_force_weight()
            if abs(np.log(self.force_weight / s)) < _WEIGHT_TOLERANCE:
                break
        prior = self.settings.prior
        if prior is not None and not prior.empty:
            self._solve_prior(prior, self._solved_weight)
        else:
            self.prior_result = None
        return result

    def _solve_weighted(self, s: float) -> CGResult:
        # the problem in the weighted unknowns Z' = S Z S (M23)
        layout, solver = self.layout, self.settings.solver
        S, Si = weight_matrix(s), weight_matrix(1.0 / s)
        sw = self.sums if s == 1.0 else self.sums.weighted(s)
        warm = self.Z_data if self.Z_data is not None else self.Z
        Z0 = None if warm is None else S @ warm @ S
        if self.settings.lag:
            # Z and the lag together (M52)-(M53); the lag does not change with the weight
            Z1 = None if self._Z1 is None else S @ self._Z1 @ S
            lagged = solve_with_lag(
                sw, Z0, Z1, layout=layout, settings=solver, max_lag=self.settings.max_lag
            )
            res, self.lag = lagged.result, lagged.lag
            self._Z1 = Si @ lagged.Z1 @ Si
            self.lag_information = lagged.information
            sw = sw.shifted(self.lag)
        else:
            res = solve(sw, Z0, layout=layout, settings=solver)
        Z = Si @ res.Z @ Si
        self.result = CGResult(Z, res.iterations, res.gradient_norm, res.converged)
        if self.settings.consistent:
            # warm: from the last solve's central path too, in this weighting
            last = () if Z0 is None or self.constrained is None else self.constrained.path
            c = consistent_solve(
                sw, Z0, layout=layout, settings=solver, unconstrained=res.Z,
                path=[(mu, S @ Zp @ S) for mu, Zp in last],
            )  # fmt: skip
            self.constrained = ConstrainedResult(
                Si @ c.Z @ Si,
                Si @ c.Z_unconstrained @ Si,
                c.active,
                c.distance,
                c.J_increase,
                c.newton_steps,
                c.cg_iterations,
                tuple((mu, Si @ Zp @ Si) for mu, Zp in c.path),
            )
            Z = self.constrained.Z
        self.Z = self.Z_data = layout.project(Z)
        self._solved_weight = s
        return self.result

    def _solve_prior(self, prior: Prior, s: float) -> None:
        """The estimate with the prior (:mod:`fayet_ros.core.posterior`) in the weighting s of
        the data-only one, warm from the last solve with the same prior (a changed prior
        searches afresh)."""
        assert self.Z_data is not None and self.result is not None  # after a data-only solve
        last = self.prior_result if self._prior_of_last == prior else None
        self._prior_of_last = prior
        problem = PriorProblem(
            self.data, s, prior, layout=self.layout, solver=self.settings.solver,
            Z_unconstrained=self.result.Z, Z_data=self.Z_data,
            warm=None if last is None else last.Z,
            warm_path=() if last is None else last.path,
        )  # fmt: skip
        if prior.body is None:
            self.prior_result = problem.bounds_only()
        else:
            H_d = 0.5 * (self.Z_data + self.Z_data.T)
            H0 = prior.body.H0(float(H_d[3, 3]))
            N = weighted_normal_equations(self.sums, s, self.layout)[0]
            sigma2, noise_from = problem.noise_scale(
                self.sums, self.scores, self.Z_data, N, lag=self.lag
            )
            around = None if prior.weight is not None else self._search_around(last)
            self.prior_result = problem.with_body(H0, N, sigma2, noise_from, around=around)
        self.Z = self.prior_result.Z

    def _search_around(self, last: PriorResult | None) -> float | None:
        """The lam to search the evidence around, or None: the whole grid (no last lam, or
        the data have grown by half since the whole grid was searched: the evidence can
        have two maxima, and a bracket can sit at one of them)."""
        grown = self.sums.duration >= _SEARCH_GROWTH * self._searched_at
        if last is None or last.lam is None or grown:
            self._searched_at = self.sums.duration
            return None
        return last.lam

    def _update_force_weight(self) -> None:
        # σ_torque / σ_force from the residual split of J at the estimate (3 components each)
        assert self.Z_data is not None  # called after a solve
        J_t, J_f = self.data.J_parts(self.Z_data)
        if J_t > 1e-15 * self.sums.c and J_f > 1e-15 * self.sums.c:
            self.force_weight = float(np.clip(np.sqrt(J_t / J_f), *_WEIGHT_RANGE))

    # ------------------------------------------------------------------ the estimate
    @property
    def data(self) -> FayetSums:
        """The sums of the wrench at the estimated clock offset (the sums themselves when the
        offset is not estimated)."""
        return self.sums.shifted(self.lag) if self.lag else self.sums

    @property
    def H(self) -> NDArray[np.float64] | None:
        """The Fayet matrix of the current estimate (None before a solve)."""
        return None if self.Z is None else 0.5 * (self.Z + self.Z.T)

    @property
    def bias(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``(force, torque)`` of the estimated bias in the estimator's wrench convention
        (None before a solve or when the bias is not estimated)."""
        if self.Z is None or not self.layout.bias:
            return None
        x = self.layout.pack(self.Z)
        return x[10:13].copy(), x[13:16].copy()

    @property
    def parameters(self) -> InertialParameters | None:
        """(m, c, I_G) of the current H, or None before a solve or if the mass is not > 0."""
        H = self.H
        if H is None or not H[3, 3] > 0:
            return None
        return InertialParameters.from_pseudo_inertia(H)

    @property
    def scores(self) -> ScoreSums:
        """The block scores the uncertainty rests on: of the longest block length that gives
        at least ``blocks_per_unknown`` blocks per unknown (else of the shortest)."""
        return in_use(self.ladder, self.settings.blocks_per_unknown * self.layout.n)

    def negate_wrench(self) -> None:
        """Take every sample so far with the wrench's sign flipped (a sensor found to report
        the reaction): Gamma -> -Gamma makes X, G and the score vectors' b parts change sign
        (J is quadratic in (Z, Gamma), so the estimate becomes -Z). Exact, no data kept."""
        for sums in (self.sums, *(level.current for level in self.ladder)):
            # Gamma and its derivative change sign; e and a (products of both) do not
            sums.X, sums.G, sums.Xd, sums.Gd = -sums.X, -sums.G, -sums.Xd, -sums.Gd
        for level in self.ladder:
            level.scores.negate_wrench()
        if self.Z is not None:
            self.Z = -self.Z
        if self.Z_data is not None:
            self.Z_data = -self.Z_data
        self.result = self.constrained = self.prior_result = None

    def fold_scores(self) -> None:
        """Fold the lag-1 products of the uncertainty into its Y0 at every block length
        (:meth:`ScoreSums.folded`: the same covariance, half the numbers to keep or send)."""
        for level in self.ladder:
            level.scores = level.scores.folded()

    def break_chain(self) -> None:
        """The next sample does not follow the last one (a new stream): no lag-1 term of the
        uncertainty between the blocks on either side."""
        for level in self.ladder:
            level.scores.break_chain()

    def uncertainty(self) -> Uncertainty | None:
        """Standard deviations and excitation of the current estimate (None before a solve
        or if the mass is not > 0). With a prior body, the posterior ones (M44): the data's
        sandwich covariance (its scores at the data-only estimate) combined with the prior's
        precision ``lam ∇²D`` at the estimate, lam at most ``SIGMA_PRIOR_WEIGHT``."""
        if self.Z is None or self.parameters is None:
            return None
        r = self.prior_result
        if r is None or r.lam is None or self.Z_data is None:
            return uncertainty(
                self.sums, self.scores, self.Z, force_weight=self.force_weight, lag=self.lag
            )
        lam = min(r.lam, SIGMA_PRIOR_WEIGHT)  # the prior trusted to ~10 % at most
        P = lam * bregman_hessian(self.H, self.layout.basis)  # type: ignore[arg-type]
        return uncertainty(
            self.sums, self.scores, self.Z, force_weight=self.force_weight, lag=self.lag,
            prior_precision=P, scores_at=self.Z_data,
        )  # fmt: skip

    def data_only_uncertainty(self) -> Uncertainty | None:
        """The uncertainty of the data-only estimate ``Z_data`` (None before a solve or if
        its mass is not > 0)."""
        Z = self.Z_data
        if Z is None or not Z[3, 3] > 0:
            return None
        return uncertainty(self.sums, self.scores, Z, force_weight=self.force_weight, lag=self.lag)

    @property
    def data_only(self) -> InertialParameters | None:
        """(m, c, I_G) of the data-only estimate (None before a solve or if m is not > 0)."""
        Z = self.Z_data
        if Z is None or not Z[3, 3] > 0:
            return None
        return InertialParameters.from_pseudo_inertia(0.5 * (Z + Z.T))

    @property
    def residual_rms(self) -> float:
        """RMS of the six wrench components' residual at the current Z [N, N m mixed]."""
        if self.Z is None or self.sums.duration <= 0:
            return float('nan')
        # J = 1/4 ∫ ||A - Gamma||^2 = 1/2 ∫ |residual wrench|^2 dt
        return float(np.sqrt(max(2.0 * self.data.J(self.Z), 0.0) / (6.0 * self.sums.duration)))

    # ------------------------------------------------------------------ persistence
    STATE_FORMAT = state.FORMAT

    def save(self, path: str | os.PathLike[str], **meta: str) -> None:
        """Write the running sums and the estimate to ``path`` atomically
        (:func:`fayet_ros.core.state.write`). ``meta``: strings stored beside (e.g. the
        settings the sums were made with)."""
        arrays = self.to_arrays()
        arrays.update({f'meta_{k}': np.array(str(v)) for k, v in meta.items()})
        state.write(path, arrays)

    def to_arrays(self) -> dict[str, NDArray]:
        """The state as plain arrays, what :meth:`save` writes and :meth:`load_arrays` reads
        (e.g. to send it to another process; :func:`fayet_ros.core.state.to_arrays`)."""
        return state.to_arrays(
            self.sums, self.ladder, unknowns=self.layout.n, force_weight=self.force_weight,
            Z=self.Z,
        )  # fmt: skip

    def load_arrays(self, arrays: Mapping[str, NDArray], **meta: str) -> None:
        """Restore the state from the arrays of :meth:`to_arrays`, checked as :meth:`load`
        checks a file (``ValueError``; the estimator is then left as it was)."""
        self._restore(dict(arrays), 'state', meta)

    def load(self, path: str | os.PathLike[str], **meta: str) -> None:
        """Restore what :meth:`save` wrote. Raises ``ValueError`` (with the reason) for a
        missing, corrupt or incompatible file, or one saved with other ``meta`` or another
        layout of the unknowns; the estimator is then left as it was."""
        self._restore(state.read(path), 'state file', meta)

    def _restore(self, arrays: dict[str, NDArray], what: str, meta: dict[str, str]) -> None:
        self.sums, self.ladder, self.Z, fw = state.restore(
            arrays, what, meta, layout=self.layout, block_lengths=self.settings.block_lengths
        )
        self.Z_data = None
        self.force_weight = fw if self.settings.force_weight is None else self.force_weight
        self.result = self.constrained = self.prior_result = None
