"""The wrench's clock against the poses': a sensor whose stamps are late, the offset estimated
jointly with H (docs/method.md §3.14), checked against a dense solve and a known offset."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import NOISY, payload_recording, preprocess, run_cli

from fayet_ros.core import fayet, solvers
from fayet_ros.core.layout import WITH_BIAS
from fayet_ros.core.sums import FayetSums


@pytest.fixture(scope='module')
def samples():
    return preprocess(payload_recording(seed=5, noise=NOISY, duration=20.0))


def test_the_shifted_sums_are_the_sums_of_the_shifted_wrench(samples):
    # J of Gamma + d dGamma from the sums' shift equals J of the sums of those samples
    d = 0.003
    s = samples
    direct = FayetSums()
    direct.add(s.Psi, s.Gamma + d * s.dGamma, s.weights)
    whole = FayetSums()
    whole.add(s.Psi, s.Gamma, s.weights, s.dGamma)
    shifted = whole.shifted(d)
    for name in ('X', 'G'):
        np.testing.assert_allclose(getattr(shifted, name), getattr(direct, name), rtol=1e-12,
                                   atol=1e-12 * np.abs(getattr(direct, name)).max())  # fmt: skip
    assert shifted.c == pytest.approx(direct.c, rel=1e-12)
    # and for the force-weighted problem (the same change of unit for dGamma as for Gamma)
    w = 0.05
    assert whole.weighted(w).shifted(d).c == pytest.approx(direct.weighted(w).c, rel=1e-12)


def test_the_lag_and_Z_agree_with_a_dense_solve_of_seventeen_unknowns(samples):
    s = samples
    sums = FayetSums()
    sums.add(s.Psi, s.Gamma - 0.004 * s.dGamma, s.weights, s.dGamma)  # as if 4 ms late
    lagged = solvers.solve_with_lag(
        sums, layout=WITH_BIAS, settings=solvers.SolverSettings(rtol=1e-12, max_iterations=200)
    )
    # oracle: least squares on [Y, -dGamma wrench] x = Gamma wrench, time-weighted
    Y = fayet.regressor(s.Psi, WITH_BIAS)  # (n, 6, 16)
    torque, force = fayet.wrench_from_gamma(s.dGamma)
    yd = -np.concatenate([torque, force], axis=1)[..., None]  # (n, 6, 1)
    A = np.concatenate([Y, yd], axis=2)
    torque, force = fayet.wrench_from_gamma(s.Gamma - 0.004 * s.dGamma)
    b = np.concatenate([torque, force], axis=1)
    sw = np.sqrt(s.weights)[:, None]
    x, *_ = np.linalg.lstsq((A * sw[..., None]).reshape(-1, 17), (b * sw).reshape(-1), rcond=None)
    assert lagged.lag == pytest.approx(x[16], abs=1e-9)
    np.testing.assert_allclose(WITH_BIAS.pack(lagged.result.Z), x[:16], rtol=0,
                               atol=1e-7 * np.abs(x[:16]).max())  # fmt: skip
    assert lagged.lag == pytest.approx(0.004, abs=5e-5)


@pytest.fixture(scope='module')
def late_bag(tmp_path_factory):
    # an F/T sensor stamped 4 ms late (its own interface, another latency), and un-zeroed
    path = tmp_path_factory.mktemp('clock') / 'late'
    proc = run_cli('fayet_simulate', str(path), '--noisy', '--seed', '2', '--stamp-offset',
                   '0.004', '--bias-force', '2', '-1', '1')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return path


def _json(*args, status=0):
    proc = run_cli('fayet_identify', *map(str, args), '--json')
    assert proc.returncode == status, proc.stderr
    return json.loads(proc.stdout)


def test_a_late_sensor_is_found_and_corrected(late_bag):
    out = _json(late_bag)  # --time-offset auto
    assert out['time_offset'] == pytest.approx(-0.004, abs=5e-4)
    assert out['settings']['time_offset'] == 'auto'
    e = out['error']
    assert e['mass_rel'] <= 1e-3 and e['com_m'] <= 0.5e-3 and e['inertia_rel'] <= 1e-2, e
    # the same bag with the offset forced to 0: what ignoring it costs
    zero = _json(late_bag, '--time-offset', '0', status=3)  # the fit fails: exit status 3
    assert zero['time_offset'] == 0.0
    assert (
        zero['error']['com_m'] > 5 * e['com_m'] and zero['error']['mass_rel'] > 5 * e['mass_rel']
    )
    # and given exactly: the same answer as estimated
    given = _json(late_bag, '--time-offset', '-0.004')
    assert given['mass'] == pytest.approx(out['mass'], rel=1e-4)


def test_a_bad_time_offset_is_refused(late_bag):
    proc = run_cli('fayet_identify', str(late_bag), '--time-offset', 'soon')
    assert proc.returncode == 2 and proc.stderr.startswith('error: ') and 'soon' in proc.stderr
