"""Contacts and payload changes: the screening of new samples against the last estimate
that fits (docs/method.md §3.16).

:class:`ResidualMonitor`: each new sample's residual, normalised,
``z_k = mean_i (r_ki / σ_i)^2`` (about 1 under the model). A run with ``z > Z_ON`` begins a
suspect; the samples from ``MARGIN`` before it are held out of the sums; the run ends after
``QUIET`` s below ``Z_OFF``. A run of less than ``BLIP`` s goes back into the sums; a longer
one was a contact (its samples counted ``contact``). While it lasts, once ``CLEAN`` s of
samples lie a whole filter span past its start, a new body is fitted to them (the bias
kept): if it explains them (ratio < ``FIT_RATIO``) where the old one does not, the payload
changed (a generalized likelihood ratio test); a push, an external wrench that no rigid body
explains as the body turns, does not pass. ``z > Z_ON`` held for ``BLIP`` s is a 5σ excursion
of a filtered noise whose correlation time is about 1 / (2 cutoff).

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fit import (
    FIT_RATIO,
    least_squares,
    residual_ratio,
    sample_residuals,
)
from fayet_ros.core.layout import INERTIAL
from fayet_ros.core.samples import Samples, concat
from fayet_ros.core.sums import FayetSums

__all__ = ['ResidualMonitor', 'Screened']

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
                self._open_run(int(ns[j]), margin)
                i = j
                continue
            assert self._run_start is not None
            ended_at = self._run_end(z, ns, i)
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

    def _open_run(self, start: int, margin: int) -> None:
        """A run starts at the stamp ``start``: the held samples within ``margin`` of it join."""
        self._run_start, self._quiet_since, self._tested_until = start, None, start
        held = _cat(self._held)
        keep = held.stamps < start - margin
        self._held = [held[keep]]
        self._run = [held[~keep]]

    def _run_end(self, z: NDArray, ns: NDArray, i: int) -> int | None:
        """Where the run ends (one past the sample that makes ``QUIET`` s below ``Z_OFF``),
        looking from sample i on; None: not in these samples."""
        for k in range(i, len(z)):
            if z[k] < Z_OFF:
                if self._quiet_since is None:
                    self._quiet_since = int(ns[k])
                elif ns[k] - self._quiet_since >= QUIET * 1e9:
                    return k + 1
            else:
                self._quiet_since = None
        return None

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
        r = residual_ratio(sums, sums.J_parts(Z), ref.sigma)
        return Z if r < FIT_RATIO else None
