"""The node's diagnostic status of the identification: its level, one-line message and
values, the frames its vectors are in."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.inertia import Consistency, InertialParameters, check_consistency
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.core.uncertainty import bias_std_in
from fayet_ros.pipeline.estimate import PARTS, Estimate
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.report.table import format_vector

__all__ = ['KNOWN_EVENTS', 'Status', 'Frames', 'in_wrench_frame', 'not_identified', 'node_status']


# Repairs of the input listed in the node's diagnostics even when 0
KNOWN_EVENTS = (
    'time_jump_back', 'pose_interpolated', 'pose_quaternion_normalised', 'payload_change',
)  # fmt: skip


@dataclass(frozen=True)
class Status:
    """A diagnostic status: ``level`` 'OK', 'WARN' or 'ERROR', a one-line ``message``,
    ``values``."""

    level: str
    message: str
    values: list[tuple[str, str]]


@dataclass(frozen=True)
class Frames:
    """The frames of the node's vectors, each that of the topic that carries it: ``body`` B
    (the COM and inertia, as ``inertia``), ``wrench`` the recorded wrench's frame_id (its bias,
    as ``~/bias``: in B axes when it is B, in W axes for a world-frame wrench);
    ``wrench_transform`` ``X_B_S`` when the wrench was moved from that frame S into B (None:
    it is in B already, or in W)."""

    body: str
    wrench: str
    wrench_transform: WrenchTransform | None = None


def in_wrench_frame(
    wrench: tuple[NDArray[np.float64], NDArray[np.float64]], transform: WrenchTransform | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A wrench (force, torque) in B (e.g. the bias estimated there), in the recorded
    wrench's own frame (``transform`` ``X_B_S``; None: the same frame)."""
    if transform is None or transform.identity:
        return wrench
    return transform.back(*wrench)


def not_identified(estimate: Estimate | None, block: float, min_blocks: int) -> str:
    """Why parts of the estimate are withheld, for the status message; ``block`` [s]: the
    shortest block length, the one whose ``min_blocks`` make the first uncertainty."""
    withheld = ', '.join(estimate.withheld if estimate else PARTS)
    u = estimate.uncertainty if estimate else None
    params = estimate.parameters if estimate else None
    if estimate is None or u is None or params is None:
        return f'not identified: {withheld}; inertia withheld'
    if not u.known:
        return (
            f'not identified yet: {withheld} (an uncertainty needs {min_blocks} blocks of '
            f'{block:g} s of data, {min_blocks * block:g} s, {u.blocks} so far); inertia withheld'
        )
    why = []
    if not u.identified['mass']:
        why.append(f'mass ±{100 * u.std_mass / params.mass:.2g} %')
    if not u.identified['com']:
        why.append(f'com ±{1e3 * float(np.linalg.norm(u.std_com)):.2g} mm')
    if not u.identified['inertia']:
        # absolute: the estimate itself may be anything then
        spread = float(u.std_inertia.max())
        why.append(f'inertia ±{spread:.2g} kg m^2 (too little angular acceleration)')
    if u.unexcited:
        why.append('unexcited: ' + ', '.join(u.unexcited))
    return f'not identified: {"; ".join(why)}; inertia withheld'


def node_status(
    identifier: Identifier,
    *,
    counts: dict[str, int],
    max_condition: float,
    silent: dict[str, tuple[str, str, float]],
    error: str = '',
    inputs: Sequence[tuple[str, str]] = (),
    frames: Frames = Frames('body', 'body'),
) -> Status:
    """The node's diagnostic status of the identification.

    ``counts``: the node's own counters (estimates published, pose/wrench messages
    received); ``silent``: per input (pose, wrench) its topic, message type and the seconds
    since its last message; ``error``: a settings error the data showed, or why no pose can be
    made from the robot's input (a robot description that does not parse, a frame not in it,
    joint states without a joint of the chain) ('' = none); ``inputs``: more values about the
    inputs (the robot's: pose source, frames, robot description); ``frames``: what each
    vector is in (:class:`Frames`), named beside it.
    ERROR with such an error; WARN while any part of the estimate is withheld, with poor
    excitation, when more than 1 % of a stream's messages are missing (gaps in its stamps),
    or when the state file cannot be relied on; never ERROR for problems of the data (they
    are counted by cause, and the node goes on)."""
    ident, est = identifier, identifier.estimate
    settings = ident.settings
    values = _input_values(ident, counts, inputs)
    problems = [g.describe(name) for name, g in ident.gaps.items() if g.warn]
    withheld = est.withheld if est else PARTS
    values.append(('withheld', ', '.join(withheld) if withheld else 'none'))
    if est is None:
        values.append(('estimate', f'none: {ident.no_estimate}'))
    params = est.parameters if est else None
    if est is None or params is None:
        duration = ident.estimator.sums.duration
        remaining = max(settings.min_duration - duration, 0.0)
        summary = f'collecting data: {duration:.1f} s, first estimate in {remaining:.1f} s'
    else:
        condition = _condition(ident, est)
        consistent = check_consistency(est.H)
        values += _estimate_values(ident, est, params, condition, consistent, frames)
        if est.fit is not None and not est.fit.ok:
            f = est.fit
            problems.append(
                f'the model does not fit ({f.residual_ratio:.0f}x the noise'
                + (f': {", ".join(f.causes)}' if f.causes else '')
                + '): inertia withheld'
            )
        if withheld and (est.fit is None or est.fit.ok):
            layout = ident.estimator.layout
            problems.append(not_identified(est, settings.estimator.min_block, layout.min_blocks))
        if not consistent.consistent:
            problems.append('estimate not physically consistent')
        if not condition <= max_condition:
            problems.append(f'poor excitation (condition number {condition:.3g})')
        c = params.com
        summary = (
            f'm {params.mass:.5g} kg, com [{c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}] m in {frames.body} '
            f'from {ident.estimator.sums.duration:.1f} s of data'
        )
    if ident.state_problem:
        problems.append(f'state file {ident.state_problem}')
    if error:
        problems.insert(0, error)
    message = '; '.join(problems) + ' - ' + summary if problems else summary
    level = 'ERROR' if error else 'WARN' if problems or withheld else 'OK'
    message += _silence(silent, settings.window if settings.window is not None else 1.0)
    # a summary first; counters that are zero after the rest
    values = [kv for kv in values if kv[1] not in ('0', '0.000')] + [
        kv for kv in values if kv[1] in ('0', '0.000')
    ]
    return Status(level, message, values)


def _input_values(
    ident: Identifier, counts: dict[str, int], inputs: Sequence[tuple[str, str]]
) -> list[tuple[str, str]]:
    # what came in and what became of it: counters, rejections, repairs, gaps, the state file
    sums, w = ident.estimator.sums, ident.window_info
    values = [
        ('samples used', str(sums.count)),
        ('data duration (s)', f'{sums.duration:.3f}'),
        ('windows', str(ident.windows)),
        ('flushes', str(ident.flushes)),
        ('estimates published', str(counts['published'])),
        ('pseudo_inertia published', str(counts['matrices'])),
        ('contact wrenches published', str(counts.get('contacts', 0))),
        ('new samples in window', str(w.new_samples)),
        ('pose messages received', str(counts['pose'])),
        ('wrench messages received', str(counts['wrench'])),
        ('pose rate (Hz)', f'{w.pose_rate:.1f}'),
        ('wrench rate (Hz)', f'{w.wrench_rate:.1f}'),
        *inputs,
    ]
    rejected = ident.rejected
    values.append(('rejected', str(sum(rejected.values()))))
    values += [(f'rejected: {cause}', str(n)) for cause, n in sorted(rejected.items())]
    events = dict.fromkeys(KNOWN_EVENTS, 0) | dict(ident.events)  # the known ones always
    values += [(f'event: {name}', str(events[name])) for name in sorted(events)]
    for name, g in ident.gaps.items():
        values += [
            (f'{name} gaps', str(g.count)),
            (f'{name} missing', str(g.missing)),
            (f'{name} missing (s)', f'{g.seconds:.3f}'),
            (f'{name} missing (%)', f'{100 * g.fraction:.3f}'),
        ]
    values.append(('window processing time (ms)', f'{w.processing_ms:.3f}'))
    values += [
        ('state file', ident.state_path or 'off'),
        ('state file status', ident.state_note),
        ('state resumed at start', ident.resumed),
        ('state saves', str(ident.saves)),
        ('state unsaved data (s)', f'{ident.unsaved:.3f}'),
    ]
    return values


def _condition(ident: Identifier, est: Estimate) -> float:
    # of the unit-diagonal normal matrix: free of the units of the parameters (the plain one
    # spans orders of magnitude between the bias and the inertia alone)
    if est.uncertainty is not None:
        return est.uncertainty.condition
    N, _ = ident.estimator.sums.normal_equations(ident.estimator.layout)
    d = np.sqrt(np.maximum(np.diag(N), 1e-300))
    return float(np.linalg.cond(N / np.outer(d, d)))


def _estimate_values(
    ident: Identifier,
    est: Estimate,
    params: InertialParameters,
    condition: float,
    consistency: Consistency,
    frames: Frames,
) -> list[tuple[str, str]]:
    # the solve, the estimate, its bias and standard deviations, the fit
    settings, w = ident.settings, ident.window_info
    in_body, in_wrench = frames.body, frames.wrench or frames.body
    constrained, result, u = est.constrained, est.result, est.uncertainty
    values = [
        ('CG iterations', str(result.iterations)),
        ('CG converged', str(result.converged)),
        ('CG gradient norm', f'{result.gradient_norm:.3e}'),
        ('solve time (ms)', f'{w.solve_ms:.3f}'),
        ('residual RMS', f'{est.residual_rms:.6g}'),
        ('force weight (m)', f'{est.force_weight:.6g}'),
        (
            'time offset (s)',
            f'{est.time_offset:+.6f}' + (' (estimated)' if settings.estimator.lag else ''),
        ),
        ('wrench sign', f'{int(est.wrench_sign):+d}' + (' (auto)' if settings.auto_sign else '')),
        ('condition number', f'{condition:.4g}'),  # unit-diagonal normal matrix
        ('physically consistent', str(consistency.consistent)),
        ('H min eigenvalue (relative)', f'{consistency.min_eigenvalue:.3e}'),
        ('constraint H > 0 active', str(bool(constrained and constrained.active))),
        (
            'unconstrained distance (relative)',
            f'{constrained.distance if constrained else 0.0:.3e}',
        ),
        ('mass (kg)', f'{params.mass:.6g}'),
        ('com (m)', f'{format_vector(params.com, ".6g")} in {in_body}'),
    ]
    if est.bias is not None:
        force, torque = in_wrench_frame(est.bias, frames.wrench_transform)
        values += [
            ('bias force (N)', f'{format_vector(force, ".6g")} in {in_wrench}'),
            ('bias torque (N m)', f'{format_vector(torque, ".6g")} in {in_wrench}'),
        ]
        std_bias = bias_std_in(u, frames.wrench_transform) if u is not None and u.known else None
        if std_bias is not None:
            values += [
                ('bias force std (N)', f'{format_vector(std_bias[0], ".6g")} in {in_wrench}'),
                ('bias torque std (N m)', f'{format_vector(std_bias[1], ".6g")} in {in_wrench}'),
            ]
    if u is not None:
        values += [
            ('mass std (kg)', f'{u.std_mass:.3g}'),
            ('com std (m)', f'{format_vector(u.std_com, ".3g")} in {in_body}'),
            ('inertia std max (kg m^2)', f'{float(u.std_inertia.max()):.3g}'),
            (
                'unexcited directions',
                f'{"; ".join(u.unexcited)} (in {in_body})' if u.unexcited else 'none',
            ),
            ('uncertainty blocks', str(u.blocks)),
        ]
        values += [(f'identified: {p}', str(bool(est.identified[p]))) for p in PARTS]
    if est.fit is not None:
        f = est.fit
        values += [
            ('fit', 'ok' if f.ok else 'FAILS'),
            ('fit residual ratio', f'{f.residual_ratio:.3g}'),
            ('fit warnings', ' | '.join(f.warnings) or 'none'),
        ]
    return values


def _silence(silent: dict[str, tuple[str, str, float]], window: float) -> str:
    # the inputs quiet for longer than two windows (and a second), for the message's end
    quiet = [
        f'no {kind} on {topic} ({msg_type}) for {seconds:.1f} s'
        for kind, (topic, msg_type, seconds) in silent.items()
        if seconds > max(2 * window, 1.0)
    ]
    return ' (' + '; '.join(quiet) + ')' if quiet else ''
