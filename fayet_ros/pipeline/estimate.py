"""What the pipeline returns: an :class:`Estimate` per solve, the :class:`Segment` of one
payload between two changes, and the :class:`WindowInfo` of the last window.

Withheld: the parts of an estimate (mass, com, inertia) that are not identified
(:class:`fayet_ros.core.uncertainty.Uncertainty`) or whose model does not fit; a consumer
that loads the estimate as a payload model should get it only when nothing is withheld.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.barrier import ConstrainedResult
from fayet_ros.core.estimator import PriorResult
from fayet_ros.core.fit import Fit
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.solvers import CGResult
from fayet_ros.core.uncertainty import Uncertainty

__all__ = ['PARTS', 'Estimate', 'Segment', 'WindowInfo']


#: The parts of an estimate that are identified (or not) each on their own.
PARTS = ('mass', 'com', 'inertia')


# Fewest samples in the sums for a solve
MIN_SAMPLES = 20


@dataclass(frozen=True)
class Estimate:
    """One solve of the pipeline.

    ``stamp``: header stamp [ns] of the newest sample in the sums; ``Z``: the unknowns
    (``H`` its symmetric part); ``parameters``: (m, c, I_G), None if the mass is not > 0;
    ``bias``: (force [N], torque [N m]) in the recorded wrench's own axes and sign (before
    ``wrench_sign``), None when not estimated; ``uncertainty``; ``result``: the CG of the
    unconstrained problem; ``constrained``: the H ≻ 0 solve (None when not configured);
    ``samples``, ``duration`` [s]: in the sums; ``solve_seconds``: wall time of the solve;
    ``wrench_sign``: +1 when the recorded wrench is what acts on the body, -1 when the sensor
    reports the reaction (as set, or as decided from the data); ``time_offset`` [s]: what
    puts the wrench stamps on the pose clock (as set plus as estimated); with a prior
    (``EstimatorSettings.prior``): ``prior`` (:class:`~fayet_ros.core.estimator.PriorResult`),
    ``Z_data`` the data-only estimate beside it and ``data_only_uncertainty`` its
    uncertainty (``uncertainty`` is then the posterior one, docs/method.md (M44)).
    """

    stamp: int
    Z: NDArray[np.float64]
    parameters: InertialParameters | None
    bias: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    uncertainty: Uncertainty | None
    result: CGResult
    constrained: ConstrainedResult | None
    residual_rms: float
    force_weight: float
    samples: int
    duration: float
    solve_seconds: float
    wrench_sign: float = 1.0
    time_offset: float | None = None
    prior: PriorResult | None = None
    Z_data: NDArray[np.float64] | None = None
    data_only_uncertainty: Uncertainty | None = None
    fit: Fit | None = None

    @property
    def H(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z + self.Z.T)

    @property
    def H_data(self) -> NDArray[np.float64]:
        """H of the data-only estimate (the estimate itself without a prior)."""
        Z = self.Z if self.Z_data is None else self.Z_data
        return 0.5 * (Z + Z.T)

    @property
    def identified(self) -> dict[str, bool]:
        """Per part: the data determine it and the model fits (``fit.ok``)."""
        u = self.uncertainty
        fits = self.fit is None or self.fit.ok
        if u is None or self.parameters is None:
            return dict.fromkeys(PARTS, False)
        return {part: bool(u.identified[part]) and fits for part in PARTS}

    @property
    def withheld(self) -> tuple[str, ...]:
        """Parts not identified (all of them without an uncertainty or a positive mass, or
        when the model does not fit)."""
        return tuple(part for part, known in self.identified.items() if not known)


@dataclass(frozen=True)
class Segment:
    """The estimate of one payload between two changes: ``start``, ``end`` [ns]: header
    stamps of its first and last samples (a change's stamp ends one and starts the next)."""

    start: int
    end: int
    estimate: Estimate


@dataclass
class WindowInfo:
    """What happened in the last processed window (for diagnostics)."""

    pose_rate: float = float('nan')
    wrench_rate: float = float('nan')
    new_samples: int = 0
    processing_ms: float = float('nan')
    solve_ms: float = float('nan')
