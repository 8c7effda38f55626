"""Every output format of an identification, in one place: the JSON object and the table of
``fayet_identify``, the plot, the errors against a known truth, the node's diagnostic status,
and the conversion between :class:`~fayet_ros.core.inertia.InertialParameters` and the fields of
``geometry_msgs/Inertia``.

Words: ``identification`` is a :class:`fayet_ros.pipeline.identification.Identification`;
errors are mass relative, centre of mass distance [m], inertia about the COM (Frobenius norm of the
difference, relative). No ROS here: messages are read and filled through their field names,
which rclpy's and rosbags' message classes share.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
from dataclasses import dataclass
import json
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fit import Fit
from fayet_ros.core.inertia import InertialParameters, check_consistency
from fayet_ros.core.priors import Prior
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.core.uncertainty import Uncertainty, bias_std_in
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import PARTS, Estimate
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.stages.gaps import Gaps

if TYPE_CHECKING:  # the offline module reads bags (rosbags): not needed by the node
    from fayet_ros.pipeline.identification import Identification

__all__ = [
    'errors',
    'inertia_fields',
    'parameters_of_inertia',
    'identification_json',
    'identification_table',
    'plot',
    'Status',
    'Frames',
    'in_wrench_frame',
    'node_status',
    'saved_texts',
]

# Repairs of the input listed in the node's diagnostics even when 0
KNOWN_EVENTS = (
    'time_jump_back', 'pose_interpolated', 'pose_quaternion_normalised', 'payload_change',
)  # fmt: skip


# ---------------------------------------------------------------------- conversions
def errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """``mass_rel``, ``com_m`` [m], ``inertia_rel`` (Frobenius, relative) of est vs truth."""
    return {
        'mass_rel': abs(est.mass - truth.mass) / truth.mass,
        'com_m': float(np.linalg.norm(est.com - truth.com)),
        'inertia_rel': float(
            np.linalg.norm(est.inertia - truth.inertia) / np.linalg.norm(truth.inertia)
        ),
    }


def inertia_fields(p: InertialParameters) -> dict[str, Any]:
    """The fields of a ``geometry_msgs/Inertia``: ``m``, ``com`` (x, y, z), ``ixx`` .. ``izz``
    (inertia about the COM, URDF convention ``ixy = -∫ x y dm``)."""
    I_G = p.inertia
    return {
        'm': float(p.mass),
        'com': tuple(float(c) for c in p.com),
        'ixx': float(I_G[0, 0]),
        'ixy': float(I_G[0, 1]),
        'ixz': float(I_G[0, 2]),
        'iyy': float(I_G[1, 1]),
        'iyz': float(I_G[1, 2]),
        'izz': float(I_G[2, 2]),
    }


def fill_inertia(msg: Any, p: InertialParameters) -> Any:
    """Fill a ``geometry_msgs/Inertia`` message object from p; returns it."""
    f = inertia_fields(p)
    msg.m = f['m']
    msg.com.x, msg.com.y, msg.com.z = f['com']
    for name in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'):
        setattr(msg, name, f[name])
    return msg


def parameters_of_inertia(m: Any) -> InertialParameters:
    """InertialParameters of a ``geometry_msgs/Inertia`` message (any message class)."""
    inertia = [[m.ixx, m.ixy, m.ixz], [m.ixy, m.iyy, m.iyz], [m.ixz, m.iyz, m.izz]]
    return InertialParameters(m.m, np.array([m.com.x, m.com.y, m.com.z]), np.array(inertia))


def _list(v: NDArray | None) -> list | None:
    return None if v is None else np.asarray(v).tolist()


# ---------------------------------------------------------------------- fayet_identify
def estimate_json(est: Estimate | None) -> dict[str, Any]:
    """The estimate's fields of the JSON (mass, com, inertia, pseudo_inertia, bias, std,
    excitation, ...), shared by ``fayet_identify --json`` and the node's ``~/save``."""
    p = est.parameters if est is not None else None
    H = est.H if est is not None else None
    consistency = check_consistency(H) if H is not None else None
    out: dict[str, Any] = {
        'mass': p.mass if p else None,
        'com': _list(p.com) if p else None,
        'inertia': _list(p.inertia) if p else None,
        'principal_moments': _list(p.principal_moments) if p else None,
        'pseudo_inertia': _list(H),
        'physically_consistent': bool(consistency.consistent) if consistency else False,
        'cg_iterations': est.result.iterations if est else 0,
        'residual_rms': est.residual_rms if est else float('nan'),
        'force_weight': est.force_weight if est else None,
        'wrench_sign': int(est.wrench_sign) if est else None,
        'time_offset': est.time_offset if est else None,
    }
    if est is None:
        return out
    out['bias'] = bias_json(est)
    if est.constrained is not None:
        H_u = est.constrained.H_unconstrained
        out['unconstrained'] = {
            'pseudo_inertia': _list(H_u),
            'physically_consistent': bool(check_consistency(H_u).consistent),
            'distance': float(np.linalg.norm(est.H - H_u) / np.linalg.norm(est.H)),
        }
    u = est.uncertainty
    if u is not None:
        out['std'] = std_json(u)
        out['excitation'] = {
            'condition': u.condition,
            'unexcited': list(u.unexcited),
            'identified': est.identified,
            'blocks': u.blocks,
        }
    out['fit'] = fit_json(est.fit)
    return out


def fit_json(fit: Fit | None) -> dict[str, Any] | None:
    """JSON ``fit``: ok, residual_ratio, warnings; and the residual, the noise it is
    compared with (force [N], torque [N m] RMS per axis), the poses' share of that noise and
    the named causes."""
    if fit is None:
        return None
    return {
        'ok': bool(fit.ok),
        'residual_ratio': float(fit.residual_ratio),
        'warnings': list(fit.warnings),
        'residual': {'force': fit.residual[0], 'torque': fit.residual[1]},
        'noise': {'force': fit.noise[0], 'torque': fit.noise[1]},
        'pose_noise_share': fit.pose_noise_share,
        'causes': list(fit.causes),
    }


def gaps_json(gaps: dict[str, Gaps]) -> dict[str, dict[str, Any]]:
    """JSON ``gaps``: per stream (pose, wrench) the gaps of its header stamps: ``count``,
    ``missing`` messages, ``seconds`` without data, ``fraction`` of the ``expected``
    messages missing, the nominal ``interval`` [s] (null until known), and ``warning``, the
    line printed when more than 1 % is missing (null otherwise)."""
    return {
        name: {**dataclasses.asdict(g), 'warning': g.describe(name) if g.warn else None}
        for name, g in gaps.items()
    }


def _gaps_line(gaps: dict[str, Gaps]) -> str:
    return '; '.join(
        f'{name} {g.count} ({g.missing} missing of {g.expected}, {100 * g.fraction:.2f} %, '
        f'{g.seconds:.3f} s)'
        for name, g in gaps.items()
    )


def segments_json(res: Identification) -> list[dict[str, Any]]:
    """JSON ``segments`` (``--segments``): one object per payload between changes, start and
    end in header-stamp seconds; the last is the top-level estimate."""
    out = []
    for seg in res.segments:
        p = seg.estimate.parameters
        out.append({
            'start': seg.start * 1e-9,
            'end': seg.end * 1e-9,
            'mass': p.mass if p else None,
            'com': _list(p.com) if p else None,
            'inertia': _list(p.inertia) if p else None,
            'pseudo_inertia': _list(seg.estimate.H),
            'samples': seg.estimate.samples,
            'identified': seg.estimate.identified,
            'fit_ok': bool(seg.estimate.fit.ok) if seg.estimate.fit else None,
        })  # fmt: skip
    return out


def std_json(u: Uncertainty) -> dict[str, Any]:
    """The standard deviations of an estimate (None where unknown)."""
    return {
        'mass': float(u.std_mass) if u.known else None,
        'com': _list(u.std_com) if u.known else None,
        'inertia': _list(u.std_inertia) if u.known else None,
        'bias': (
            {'force': _list(u.std_bias_force), 'torque': _list(u.std_bias_torque)}
            if u.known and u.std_bias_force is not None
            else None
        ),
    }


def _relative(H: NDArray, ref: NDArray) -> dict[str, float]:
    # how far H is from ref: relative Frobenius distance of H and of the inertia about the COM
    out = {'distance': float(np.linalg.norm(H - ref) / np.linalg.norm(ref))}
    if H[3, 3] > 0 and ref[3, 3] > 0:
        a, b = (
            InertialParameters.from_pseudo_inertia(H),
            InertialParameters.from_pseudo_inertia(ref),
        )
        out['inertia'] = float(np.linalg.norm(a.inertia - b.inertia) / np.linalg.norm(b.inertia))
    return out


def _body_json(H: NDArray) -> dict[str, Any]:
    p = InertialParameters.from_pseudo_inertia(H)
    return {
        'mass': p.mass,
        'com': _list(p.com),
        'inertia': _list(p.inertia),
        'pseudo_inertia': _list(H),
    }


#: How the standard deviations are made with a prior body (docs/method.md (M44))
PRIOR_STD = (
    'posterior: (C^-1 + min(lam, 100) Hess D(H || H0))^-1, C the sandwich covariance of the '
    "data (its scores at the data-only estimate), Hess D the Bregman term's Hessian at the "
    'estimate; the weight capped at 100: the prior trusted to about 10 % at most'
)


def prior_json(est: Estimate, prior: Prior | None) -> dict[str, Any] | None:
    """JSON ``prior``: what was used (bounds, body), the weight and how it was chosen, how
    far the estimate moved from the data-only one and from the prior, the data-only
    estimate with its standard deviations, and how the standard deviations are computed."""
    r = est.prior
    if prior is None or prior.empty or r is None:
        return None
    H, H_d = est.H, est.H_data
    out: dict[str, Any] = {'bounds': None, 'body': None, 'weight': None}
    if prior.bounds is not None:
        b = prior.bounds
        out['bounds'] = {
            'source': b.source,
            'conditions': list(b.names),
            'margins': _list(b.margins(H)),
            'satisfied': b.satisfied(H),
            'data_only_satisfied': b.satisfied(H_d),
        }
    moved: dict[str, Any] = {'from_data_only': _relative(H, H_d)}
    if prior.body is not None and r.H0 is not None:
        out['body'] = {
            'kind': prior.body.kind,
            'source': prior.body.source,
            'scaled_to_mass': prior.body.scale_to_mass,
            **_body_json(r.H0),
        }
        out['weight'] = {
            'lambda': r.lam,
            'w': r.w,
            'noise_variance': r.sigma2,
            'noise_from': r.noise_from,
            'mode': 'auto' if r.auto else 'given',
            'method': 'evidence (Laplace) maximised over lambda' if r.auto else 'given',
            'log_evidence': r.log_evidence,
        }
        moved['from_prior'] = _relative(H, r.H0)
        moved['data_only_from_prior'] = _relative(H_d, r.H0)
    out['moved'] = moved
    data_only: dict[str, Any] = _body_json(H_d) if H_d[3, 3] > 0 else {}
    du = est.data_only_uncertainty
    data_only['std'] = std_json(du) if du is not None else None
    data_only['identified'] = (
        {k: bool(v) for k, v in du.identified.items()} if du is not None else None
    )
    out['data_only'] = data_only
    out['std'] = (
        PRIOR_STD
        if prior.body is not None
        else 'the sandwich covariance of the data at the estimate (the bounds are constraints)'
    )
    out['solves'] = r.solves
    return out


def settings_json(settings: PipelineSettings) -> dict[str, Any]:
    """What the estimate was made with: frames, sign, gravity, filter, unknowns."""
    pre = settings.preprocess
    return {
        'wrench_frame': pre.wrench_frame,
        'wrench_sign': 'auto' if settings.auto_sign else int(pre.wrench_sign),
        'gravity': list(pre.gravity),
        'cutoff': pre.cutoff,
        'bias': 'estimate' if settings.estimator.bias else 'zero',
        'time_offset': 'auto' if settings.estimator.lag else settings.time_offset,
        'window': settings.window,
        'half_life': settings.estimator.half_life,
    }


def identification_json(res: Identification) -> dict[str, Any]:
    """The JSON object of ``fayet_identify --json`` (field names: README)."""
    est, p = res.estimate, res.parameters
    out = estimate_json(est)
    out.update({
        'samples': res.samples,
        'rejected': int(sum(res.rejected.values())),
        'rejected_by_cause': res.rejected,
        'duration': res.duration,
        'pose_topic': res.pose_topic,
        'wrench_topic': res.wrench_topic,
        'messages': {'pose': res.messages[0], 'wrench': res.messages[1]},
        'events': res.events,
        'gaps': gaps_json(res.gaps),
        'settings': settings_json(res.settings),
        'prior': prior_json(est, res.settings.estimator.prior) if est is not None else None,
    })  # fmt: skip
    if res.source.kind != 'pose':
        out['pose_source'] = pose_source_json(res)
    if res.salvaged is not None:
        out['salvaged'] = dataclasses.asdict(res.salvaged)
    if res.settings.on_change == 'reset':
        out['segments'] = segments_json(res)
    if res.truth is not None:
        t = res.truth
        out['truth'] = {'mass': t.mass, 'com': _list(t.com), 'inertia': _list(t.inertia)}
        if p is not None:
            out['error'] = errors(p, t)
    return out


def bias_json(est: Estimate) -> dict[str, Any]:
    """``{force [3] N, torque [3] N m, estimated}``: the sensor's offset in the recorded
    stream's own axes and sign (zeros when not estimated)."""
    if est.bias is None:
        return {'force': [0.0] * 3, 'torque': [0.0] * 3, 'estimated': False}
    return {'force': _list(est.bias[0]), 'torque': _list(est.bias[1]), 'estimated': True}


def _fmt_vec(v: NDArray, scale: float = 1.0, digits: int = 5) -> str:
    return '[' + ', '.join(f'{scale * x:+.{digits}f}' for x in v) + ']'


def pose_source_json(res: Identification) -> dict[str, Any]:
    """Where the poses came from (joint states or TF): kind, W, B, the sensor's frame S, the
    wrench's change of frame X_B_S (None: none), the chain's joints (or moving TF frames) and
    the robot description's source."""
    s = res.source
    return {
        'kind': s.kind,
        'base_frame': s.base_frame,
        'body_frame': s.body_frame,
        'sensor_frame': s.sensor_frame,
        'wrench_transform': _list(s.wrench_transform.X) if s.wrench_transform else None,
        'joints' if s.kind == 'joint_states' else 'moving_frames': list(s.joints),
        'robot_description': s.urdf or None,
    }


def identification_table(res: Identification) -> str:
    """The table ``fayet_identify`` prints by default."""
    est, p, truth = res.estimate, res.parameters, res.truth
    rejected = res.rejected
    causes = ' (' + ', '.join(f'{k} {v}' for k, v in rejected.items()) + ')' if rejected else ''
    src = res.source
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
    if est is None or p is None:
        lines.append('estimate      none (no mass could be identified from these data)')
        return '\n'.join(lines)
    consistent = check_consistency(est.H).consistent
    lines.append(
        f'consistent    {"yes" if consistent else "NO"} (H positive definite, triangle inequality)'
    )
    lines.append('')
    header = f'{"":14s}{"estimate":>36s}'
    if truth is not None:
        header += f'{"truth":>36s}{"error":>14s}'
    lines.append(header)
    err = errors(p, truth) if truth is not None else None
    rows = [
        ('mass [kg]', f'{p.mass:.6f}', truth and f'{truth.mass:.6f}',
         err and f'{100 * err["mass_rel"]:.4f} %'),
        ('com [mm]', _fmt_vec(p.com, 1e3, 3), truth and _fmt_vec(truth.com, 1e3, 3),
         err and f'{1e3 * err["com_m"]:.4f} mm'),
        ('moments [kg m2]', _fmt_vec(p.principal_moments, 1.0, 6),
         truth and _fmt_vec(truth.principal_moments, 1.0, 6),
         err and f'{100 * err["inertia_rel"]:.4f} %'),
    ]  # fmt: skip
    for name, value, true, e in rows:
        line = f'{name:14s}{value:>36s}'
        if truth is not None:
            line += f'{true:>36s}{e:>14s}'
        lines.append(line)
    lines.append('')
    u = est.uncertainty
    if u is not None and u.known:
        lines.append(
            f'std           mass {u.std_mass:.2e} kg, com {_fmt_vec(u.std_com, 1e3, 4)} mm, '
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
            lines.append(
                f'segment       {seg.start * 1e-9:.3f}-{seg.end * 1e-9:.3f} s: '
                + (f'mass {sp.mass:.5f} kg, com {_fmt_vec(sp.com, 1e3, 3)} mm' if sp else 'none')
            )
    if est.time_offset is not None:
        how = 'estimated' if res.settings.estimator.lag else 'given'
        lines.append(
            f'time offset   {1e3 * est.time_offset:+.3f} ms added to the wrench stamps ({how})'
        )
    if est.bias is not None:
        lines.append(
            f'bias          force {_fmt_vec(est.bias[0], 1.0, 4)} N, '
            f"torque {_fmt_vec(est.bias[1], 1.0, 5)} N m (the sensor's offset)"
        )
    c = est.constrained
    if c is not None and c.active:
        lines.append(
            f'constrained   the least-squares H was not positive definite; the '
            f'consistent one differs by {100 * c.distance:.2f} %'
        )
    prior = prior_json(est, res.settings.estimator.prior)
    if prior is not None:
        if prior['bounds'] is not None:
            b = prior['bounds']
            lines.append(
                f'bounds        {b["source"]}: '
                + ('satisfied' if b['satisfied'] else 'NOT satisfied')
                + (
                    ' (the data alone: '
                    + ('inside' if b['data_only_satisfied'] else 'outside')
                    + ')'
                )
            )
        if prior['body'] is not None:
            wt, mv = prior['weight'], prior['moved']
            lines.append(
                f'prior body    {prior["body"]["kind"]} {prior["body"]["source"]}, weight '
                f'{wt["lambda"]:.3g} ({wt["mode"]}); the estimate is '
                f'{100 * mv["from_data_only"].get("inertia", float("nan")):.1f} % (inertia) from '
                f'the data alone, {100 * mv["from_prior"].get("inertia", float("nan")):.1f} % '
                'from the prior'
            )
    if res.events:
        lines.append('events        ' + ', '.join(f'{k} {v}' for k, v in res.events.items()))
    lines.append('')
    lines.append('inertia about the COM, B axes [kg m2]:')
    lines.extend('  ' + _fmt_vec(row, 1.0, 7) for row in p.inertia)
    lines.append('pseudo-inertia H (Fayet global inertia):')
    lines.extend('  ' + _fmt_vec(row, 1.0, 7) for row in est.H)
    if err is not None:
        lines.append('(inertia error: Frobenius norm of the difference, relative)')
    return '\n'.join(lines)


def plot(res: Identification, path: str) -> None:
    """Mass [kg], COM [mm] and the inertia's diagonal about the COM [kg m²] per window, each
    with its ±2σ band, the truth when known and a dotted line where the quantity became
    identified; a PNG at path. The plot reads the estimates made: it changes none of them
    (the final estimate is the same cold solve with or without windows). Raises ValueError
    when there is nothing to plot."""
    import matplotlib  # only here: it costs 0.3 s of start-up

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    made = [e for e in res.history if e.parameters is not None]
    if not made:
        raise ValueError('nothing to plot: no estimate was made')
    t0 = made[0].stamp
    t = np.array([(e.stamp - t0) * 1e-9 for e in made])
    params = [e.parameters for e in made if e.parameters is not None]
    # (title, unit, values (n, k), std (n, k), labels, the group of Uncertainty.identified)
    mass = np.array([[q.mass] for q in params])
    com = 1e3 * np.array([q.com for q in params])
    inertia = np.array([np.diag(q.inertia) for q in params])
    nan = np.full(3, np.nan)
    std = [
        (u.std_mass, 1e3 * u.std_com, np.diag(u.std_inertia))
        if u is not None
        else (np.nan, nan, nan)
        for u in (e.uncertainty for e in made)
    ]
    rows = [
        ('mass', 'kg', mass, np.array([[s[0]] for s in std]), ['m'], 'mass'),
        ('centre of mass', 'mm', com, np.array([s[1] for s in std]), ['x', 'y', 'z'], 'com'),
        ('inertia about the COM', 'kg m²', inertia, np.array([s[2] for s in std]),
         ['Ixx', 'Iyy', 'Izz'], 'inertia'),
    ]  # fmt: skip
    truth = res.truth
    true_values: list[NDArray[np.float64]] | None = (
        None
        if truth is None
        else [np.array([truth.mass]), 1e3 * np.asarray(truth.com), np.diag(truth.inertia)]
    )
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 9))
    for r, (ax, (title, unit, values, sigma, labels, group)) in enumerate(
        zip(axes, rows, strict=True)
    ):
        for i, label in enumerate(labels):
            color = f'C{i}'
            ax.plot(t, values[:, i], color=color, label=label)
            band = np.isfinite(sigma[:, i])
            ax.fill_between(
                t, values[:, i] - 2 * sigma[:, i], values[:, i] + 2 * sigma[:, i],
                where=band, color=color, alpha=0.2, lw=0,
            )  # fmt: skip
            if true_values is not None:
                ax.axhline(true_values[r][i], color=color, ls='--', lw=0.8)
        when = next(
            (
                tk
                for tk, e in zip(t, made, strict=True)
                if e.uncertainty and e.uncertainty.identified[group]
            ),
            None,
        )
        if when is not None:
            ax.axvline(when, color='k', ls=':', lw=1.0, label=f'identified at {when:.1f} s')
        ax.set_ylabel(f'{title} [{unit}]')
        ax.legend(loc='best', fontsize='small')
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('data time since the first estimate [s]')
    note = ', dashed: the truth' if truth is not None else ''
    fig.suptitle(
        f'fayet_identify: the estimate per window, ±2σ shaded{note} ({res.samples} samples)'
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------- fayet_node
@dataclass(frozen=True)
class Status:
    """A diagnostic status: ``level`` 'OK', 'WARN' or 'ERROR', a one-line ``message``,
    ``values``."""

    level: str
    message: str
    values: list[tuple[str, str]]


def _vector(v: Sequence[float] | NDArray, digits: int = 6) -> str:
    return '[' + ', '.join(f'{float(x):.{digits}g}' for x in v) + ']'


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
    """Why parts of the estimate are withheld, for the status message."""
    withheld = ', '.join(estimate.withheld if estimate else PARTS)
    u = estimate.uncertainty if estimate else None
    params = estimate.parameters if estimate else None
    if estimate is None or u is None or params is None:
        return f'not identified: {withheld}; inertia withheld'
    if not u.known:
        return (
            f'not identified yet: {withheld} (an uncertainty needs {min_blocks} blocks of '
            f'{block:g} s of data, {u.blocks} so far); inertia withheld'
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
    sums, w = ident.estimator.sums, ident.window_info
    settings = ident.settings
    in_body, in_wrench = frames.body, frames.wrench or frames.body
    problems = []
    values: list[tuple[str, str]] = [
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
    gaps = ident.gaps
    for name, g in gaps.items():
        values += [
            (f'{name} gaps', str(g.count)),
            (f'{name} missing', str(g.missing)),
            (f'{name} missing (s)', f'{g.seconds:.3f}'),
            (f'{name} missing (%)', f'{100 * g.fraction:.3f}'),
        ]
        if g.warn:
            problems.append(g.describe(name))
    values.append(('window processing time (ms)', f'{w.processing_ms:.3f}'))
    values += [
        ('state file', ident.state_path or 'off'),
        ('state file status', ident.state_note),
        ('state resumed at start', ident.resumed),
        ('state saves', str(ident.saves)),
        ('state unsaved data (s)', f'{ident.unsaved:.3f}'),
    ]
    withheld = est.withheld if est else PARTS
    values.append(('withheld', ', '.join(withheld) if withheld else 'none'))
    if est is None:
        values.append(('estimate', f'none: {ident.no_estimate}'))
    params = est.parameters if est else None
    if est is None or params is None:
        remaining = max(settings.min_duration - sums.duration, 0.0)
        summary = f'collecting data: {sums.duration:.1f} s, first estimate in {remaining:.1f} s'
    else:
        # of the unit-diagonal normal matrix: free of the units of the parameters (the plain
        # one spans 1e4 between the bias and the inertia alone)
        if est.uncertainty is not None:
            condition = est.uncertainty.condition
        else:
            N, _ = sums.normal_equations(ident.estimator.layout)
            d = np.sqrt(np.maximum(np.diag(N), 1e-300))
            condition = float(np.linalg.cond(N / np.outer(d, d)))
        consistency = check_consistency(est.H)
        constrained, result, u = est.constrained, est.result, est.uncertainty
        values += [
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
            (
                'wrench sign',
                f'{int(est.wrench_sign):+d}' + (' (auto)' if settings.auto_sign else ''),
            ),
            ('condition number', f'{condition:.4g}'),  # unit-diagonal normal matrix
            ('physically consistent', str(consistency.consistent)),
            ('H min eigenvalue (relative)', f'{consistency.min_eigenvalue:.3e}'),
            ('constraint H > 0 active', str(bool(constrained and constrained.active))),
            (
                'unconstrained distance (relative)',
                f'{constrained.distance if constrained else 0.0:.3e}',
            ),
            ('mass (kg)', f'{params.mass:.6g}'),
            ('com (m)', f'{_vector(params.com)} in {in_body}'),
        ]
        if est.bias is not None:
            force, torque = in_wrench_frame(est.bias, frames.wrench_transform)
            values += [
                ('bias force (N)', f'{_vector(force)} in {in_wrench}'),
                ('bias torque (N m)', f'{_vector(torque)} in {in_wrench}'),
            ]
            std_bias = (
                bias_std_in(u, frames.wrench_transform) if u is not None and u.known else None
            )
            if std_bias is not None:
                values += [
                    ('bias force std (N)', f'{_vector(std_bias[0])} in {in_wrench}'),
                    ('bias torque std (N m)', f'{_vector(std_bias[1])} in {in_wrench}'),
                ]
        if u is not None:
            values += [
                ('mass std (kg)', f'{u.std_mass:.3g}'),
                ('com std (m)', f'{_vector(u.std_com, 3)} in {in_body}'),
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
            if not f.ok:
                problems.append(
                    f'the model does not fit ({f.residual_ratio:.0f}x the noise'
                    + (f': {", ".join(f.causes)}' if f.causes else '')
                    + '): inertia withheld'
                )
        if withheld and (est.fit is None or est.fit.ok):
            layout = ident.estimator.layout
            problems.append(not_identified(est, settings.estimator.block, layout.min_blocks))
        if not consistency.consistent:
            problems.append('estimate not physically consistent')
        if not condition <= max_condition:
            problems.append(f'poor excitation (condition number {condition:.3g})')
        c = params.com
        summary = (
            f'm {params.mass:.5g} kg, com [{c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}] m in {in_body} '
            f'from {sums.duration:.1f} s of data'
        )
    if ident.state_problem:
        problems.append(f'state file {ident.state_problem}')
    if error:
        problems.insert(0, error)
    message = '; '.join(problems) + ' - ' + summary if problems else summary
    level = 'ERROR' if error else 'WARN' if problems or withheld else 'OK'
    window = settings.window if settings.window is not None else 1.0
    quiet = [
        f'no {kind} on {topic} ({msg_type}) for {seconds:.1f} s'
        for kind, (topic, msg_type, seconds) in silent.items()
        if seconds > max(2 * window, 1.0)
    ]
    if quiet:
        message += ' (' + '; '.join(quiet) + ')'
    # a summary first; counters that are zero after the rest
    values = [kv for kv in values if kv[1] not in ('0', '0.000')] + [
        kv for kv in values if kv[1] in ('0', '0.000')
    ]
    return Status(level, message, values)


# ---------------------------------------------------------------------- a controller's formats
def urdf_link(p: InertialParameters, link_name: str = 'payload') -> str:
    """A URDF ``<link>`` with one ``<inertial>``: origin at the COM (rpy 0, the B axes), the
    mass and the inertia about the COM (URDF convention, ``ixy = -∫ x y dm``)."""
    from xml.sax.saxutils import quoteattr

    def num(x: float) -> str:
        return repr(float(x))

    c, f = p.com, inertia_fields(p)
    inertia = ' '.join(f'{k}="{num(f[k])}"' for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'))
    return '\n'.join([
        f'<link name={quoteattr(link_name)}>',
        '  <inertial>',
        f'    <origin xyz="{num(c[0])} {num(c[1])} {num(c[2])}" rpy="0 0 0"/>',
        f'    <mass value="{num(p.mass)}"/>',
        f'    <inertia {inertia}/>',
        '  </inertial>',
        '</link>',
    ])  # fmt: skip


def gravity_compensation_yaml(
    est: Estimate,
    *,
    sensor_frame: str,
    world_frame: str,
    gravity: Sequence[float],
    sensor_in_body: NDArray | None = None,
) -> str:
    """The parameters of ros2_control's GravityCompensation filter (control_toolbox
    ``control_filters/GravityCompensationWrench``: ``tool.CoG`` in the sensor frame,
    ``tool.mass``, ``tool.gravity_field`` in the world frame), and the sensor's offset (not a
    parameter of the filter: subtract it from the wrench first, or zero the sensor with it).
    ``sensor_in_body``: the pose X_B_S (4, 4) of the sensor's frame in B when the wrench was
    moved from S into B (the COM is then given in S, as the filter reads it)."""
    import yaml

    p = est.parameters
    if p is None:
        raise ValueError('no estimate with a positive mass to write')
    bias = est.bias if est.bias is not None else (np.zeros(3), np.zeros(3))
    com = np.asarray(p.com)
    if sensor_in_body is not None:  # c_S = R^T (c_B - p), X_B_S = [[R, p], [0, 1]]
        X = np.asarray(sensor_in_body)
        com = X[:3, :3].T @ (com - X[:3, 3])
    doc = {
        'gravity_compensation': {
            'type': 'control_filters/GravityCompensationWrench',
            'params': {
                'world_frame': world_frame,
                'sensor_frame': sensor_frame,
                'tool': {
                    'CoG': [float(x) for x in com],
                    'mass': float(p.mass),
                    'gravity_field': [float(g) for g in gravity],
                },
            },
        },
        'sensor_offset': {
            'frame_id': sensor_frame,
            'force': [float(x) for x in bias[0]],
            'torque': [float(x) for x in bias[1]],
            'estimated': est.bias is not None,
        },
    }
    head = (
        '# fayet_ros: the payload for ros2_control (control_toolbox GravityCompensation filter;\n'
        '# releases before tool.* take CoG.pos = tool.CoG and CoG.force = mass x gravity_field).\n'
        '# sensor_offset is what the sensor reads with no load: subtract it first.\n'
    )
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def saved_texts(
    est: Estimate,
    settings: PipelineSettings,
    *,
    link_name: str,
    sensor_frame: str,
    world_frame: str,
    sensor_in_body: NDArray | None = None,
) -> dict[str, str]:
    """The files of the node's ``~/save`` by suffix: ``.urdf`` (:func:`urdf_link`),
    ``.yaml`` (:func:`gravity_compensation_yaml`) and ``.json`` (the estimate and the
    settings)."""
    if est.parameters is None:
        raise ValueError('no estimate with a positive mass to write')
    as_json = {**estimate_json(est), 'settings': settings_json(settings)}
    return {
        '.urdf': urdf_link(est.parameters, link_name) + '\n',
        '.yaml': gravity_compensation_yaml(
            est,
            sensor_frame=sensor_frame,
            world_frame=world_frame,
            gravity=settings.preprocess.gravity,
            sensor_in_body=sensor_in_body,
        ),
        '.json': json.dumps(as_json) + '\n',
    }
