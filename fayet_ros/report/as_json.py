"""The JSON object of ``fayet_identify --json`` (field names: README) and the estimate's part
of it that the node's ``~/save`` writes; the errors against a known truth (mass relative,
centre of mass distance [m], inertia about the COM: Frobenius norm of the difference,
relative). ``res`` is a :class:`fayet_ros.pipeline.offline.Identification`."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fit import Fit
from fayet_ros.core.inertia import InertialParameters, check_consistency
from fayet_ros.core.priors import Prior
from fayet_ros.core.uncertainty import Uncertainty
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.preprocess.stages.gaps import Gaps

if TYPE_CHECKING:  # the offline module reads bags (rosbags): not needed by the node
    from fayet_ros.pipeline.identification import Identification

__all__ = ['errors', 'estimate_json', 'prior_json', 'settings_json', 'identification_json']


def errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """``mass_rel``, ``com_m`` [m], ``inertia_rel`` (Frobenius, relative) of est vs truth."""
    return {
        'mass_rel': abs(est.mass - truth.mass) / truth.mass,
        'com_m': float(np.linalg.norm(est.com - truth.com)),
        'inertia_rel': float(
            np.linalg.norm(est.inertia - truth.inertia) / np.linalg.norm(truth.inertia)
        ),
    }


def _list(v: NDArray | None) -> list | None:
    return None if v is None else np.asarray(v).tolist()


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
