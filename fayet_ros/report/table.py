"""The table ``fayet_identify`` prints by default, and the vector format the package's text
outputs share."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from numpy.typing import NDArray

from fayet_ros.core.inertia import InertialParameters, check_consistency
from fayet_ros.core.priors import Prior
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.preprocess.stages.gaps import Gaps
from fayet_ros.report.as_json import errors, prior_json

if TYPE_CHECKING:  # the offline module reads bags (rosbags): not needed by the node
    from fayet_ros.pipeline.identification import Identification

__all__ = ['format_vector', 'identification_table']


def format_vector(
    v: Sequence[float] | NDArray, spec: str, *, scale: float = 1.0, sep: str = ', '
) -> str:
    """``[a, b, c]``: each entry times ``scale`` in the format ``spec`` (``'+.3f'``), joined by
    ``sep``."""
    return '[' + sep.join(f'{scale * x:{spec}}' for x in v) + ']'


def identification_table(res: Identification) -> str:
    """The table ``fayet_identify`` prints by default: the input, the estimate beside the
    truth when known, what the estimate rests on, its matrices."""
    est, p, truth = res.estimate, res.parameters, res.truth
    lines = _input_lines(res)
    if est is None or p is None:
        lines.append('estimate      none (no mass could be identified from these data)')
        return '\n'.join(lines)
    consistent = check_consistency(est.H).consistent
    lines.append(
        f'consistent    {"yes" if consistent else "NO"} (H positive definite, triangle inequality)'
    )
    lines += ['', *_estimate_rows(p, truth), '']
    lines += _quality_lines(res, est)
    lines += _prior_lines(est, res.settings.estimator.prior)
    if res.events:
        lines.append('events        ' + ', '.join(f'{k} {v}' for k, v in res.events.items()))
    lines += ['', 'inertia about the COM, B axes [kg m2]:']
    lines += ['  ' + format_vector(row, '+.7f') for row in p.inertia]
    lines.append('pseudo-inertia H (Fayet global inertia):')
    lines += ['  ' + format_vector(row, '+.7f') for row in est.H]
    if truth is not None:
        lines.append('(inertia error: Frobenius norm of the difference, relative)')
    return '\n'.join(lines)


def _input_lines(res: Identification) -> list[str]:
    # the topics, the samples used and rejected, the gaps, the solver
    est, rejected, src = res.estimate, res.rejected, res.source
    causes = ' (' + ', '.join(f'{k} {v}' for k, v in rejected.items()) + ')' if rejected else ''
    poses = (
        f'{src.kind} {res.pose_topic}: {src.body_frame} in {src.base_frame}'
        + (f' (wrench moved from {src.sensor_frame})' if src.wrench_transform else '')
        if src.kind != 'pose'
        else f'pose {res.pose_topic}'
    )
    lines = [
        f'topics        {poses}, wrench {res.wrench_topic}',
        f'samples       {res.samples} used over {res.duration:.2f} s, '
        f'{sum(rejected.values())} rejected{causes}',
    ]
    if any(g.count for g in res.gaps.values()):
        lines.append(f'gaps          {_gaps_line(res.gaps)}')
    if est is not None:
        lines.append(
            f'solver        {est.result.iterations} CG iterations, residual RMS '
            f'{est.residual_rms:.4g}'
        )
    return lines


def _gaps_line(gaps: dict[str, Gaps]) -> str:
    return '; '.join(
        f'{name} {g.count} ({g.missing} missing of {g.expected}, {100 * g.fraction:.2f} %, '
        f'{g.seconds:.3f} s)'
        for name, g in gaps.items()
    )


def _estimate_rows(p: InertialParameters, truth: InertialParameters | None) -> list[str]:
    # mass, COM and principal moments; beside them the truth and the error when known
    header = f'{"":14s}{"estimate":>36s}'
    rows = [
        ('mass [kg]', f'{p.mass:.6f}'),
        ('com [mm]', format_vector(p.com, '+.3f', scale=1e3)),
        ('moments [kg m2]', format_vector(p.principal_moments, '+.6f')),
    ]
    if truth is None:
        return [header] + [f'{name:14s}{value:>36s}' for name, value in rows]
    err = errors(p, truth)
    known = [
        (f'{truth.mass:.6f}', f'{100 * err["mass_rel"]:.4f} %'),
        (format_vector(truth.com, '+.3f', scale=1e3), f'{1e3 * err["com_m"]:.4f} mm'),
        (format_vector(truth.principal_moments, '+.6f'), f'{100 * err["inertia_rel"]:.4f} %'),
    ]
    return [header + f'{"truth":>36s}{"error":>14s}'] + [
        f'{name:14s}{value:>36s}{true:>36s}{e:>14s}'
        for (name, value), (true, e) in zip(rows, known, strict=True)
    ]


def _quality_lines(res: Identification, est: Estimate) -> list[str]:
    # the standard deviations, what is identified, the sign, the fit, the segments, the time
    # offset, the bias and the constraint
    lines = []
    u = est.uncertainty
    if u is not None and u.known:
        com_std = format_vector(u.std_com, '+.4f', scale=1e3)
        lines.append(
            f'std           mass {u.std_mass:.2e} kg, com {com_std} mm, '
            f'inertia (max entry) {u.std_inertia.max():.2e} kg m2'
        )
    if u is not None:
        lines.append(
            'identified    '
            + ', '.join(f'{k} {"yes" if v else "NO"}' for k, v in est.identified.items())
            + f' (condition {u.condition:.3g})'
        )
        lines.extend(f'not excited   {text}' for text in u.unexcited)
    lines.append(
        f'wrench sign   {int(est.wrench_sign):+d} ('
        + ('what acts on the body' if est.wrench_sign > 0 else 'the sensor reports the reaction')
        + (', decided from the data' if res.settings.auto_sign else '')
        + ')'
    )
    if est.fit is not None:
        f = est.fit
        lines.append(
            f'fit           {"yes" if f.ok else "NO"}: residual {f.residual_ratio:.2f}x the noise '
            f'(force {f.residual[0]:.3g} N vs {f.noise[0]:.3g} N, torque {f.residual[1]:.3g} vs '
            f'{f.noise[1]:.3g} N m per axis)'
        )
        lines.extend(f'              {w}' for w in f.warnings)
    if res.settings.on_change == 'reset':  # --segments (as JSON segments)
        for seg in res.segments:
            sp = seg.estimate.parameters
            what = (
                f'mass {sp.mass:.5f} kg, com {format_vector(sp.com, "+.3f", scale=1e3)} mm'
                if sp
                else 'none'
            )
            lines.append(f'segment       {seg.start * 1e-9:.3f}-{seg.end * 1e-9:.3f} s: {what}')
    if est.time_offset is not None:
        how = 'estimated' if res.settings.estimator.lag else 'given'
        lines.append(
            f'time offset   {1e3 * est.time_offset:+.3f} ms added to the wrench stamps ({how})'
        )
    if est.bias is not None:
        force, torque = format_vector(est.bias[0], '+.4f'), format_vector(est.bias[1], '+.5f')
        lines.append(f"bias          force {force} N, torque {torque} N m (the sensor's offset)")
    c = est.constrained
    if c is not None and c.active:
        lines.append(
            f'constrained   the least-squares H was not positive definite; the '
            f'consistent one differs by {100 * c.distance:.2f} %'
        )
    return lines


def _prior_lines(est: Estimate, prior: Prior | None) -> list[str]:
    # the bounds and the prior body, as the JSON's prior says
    out = prior_json(est, prior)
    if out is None:
        return []
    lines = []
    if out['bounds'] is not None:
        b = out['bounds']
        lines.append(
            f'bounds        {b["source"]}: '
            + ('satisfied' if b['satisfied'] else 'NOT satisfied')
            + ' (the data alone: '
            + ('inside' if b['data_only_satisfied'] else 'outside')
            + ')'
        )
    if out['body'] is not None:
        wt, mv = out['weight'], out['moved']
        lines.append(
            f'prior body    {out["body"]["kind"]} {out["body"]["source"]}, weight '
            f'{wt["lambda"]:.3g} ({wt["mode"]}); the estimate is '
            f'{100 * mv["from_data_only"].get("inertia", float("nan")):.1f} % (inertia) from '
            f'the data alone, {100 * mv["from_prior"].get("inertia", float("nan")):.1f} % '
            'from the prior'
        )
    return lines
