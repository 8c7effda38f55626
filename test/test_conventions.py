"""The conventions a user gets wrong, made right by default or refused with a reason: the
sensor's sign, a cutoff above Nyquist, a closed pipe."""

from __future__ import annotations

import json
import subprocess

import pytest
from support import REPO, run_cli, script
from test_fit import _misfit


@pytest.fixture(scope='module')
def reaction_bag(tmp_path_factory):
    # most F/T sensors report the load on themselves: the sign opposite to the convention
    path = tmp_path_factory.mktemp('sign') / 'reaction'
    proc = run_cli('fayet_simulate', str(path), '--noisy', '--seed', '6', '--sensor-reaction',
                   '--bias-force', '1', '2', '-1')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return path


def _json(*args, status=0):
    proc = run_cli('fayet_identify', *map(str, args), '--json')
    assert proc.returncode == status, proc.stderr
    return json.loads(proc.stdout)


def test_the_sign_is_decided_from_the_data(reaction_bag):
    out = _json(reaction_bag)  # --wrench-sign auto by default
    assert out['wrench_sign'] == -1
    e = out['error']
    assert e['mass_rel'] <= 1e-3 and e['com_m'] <= 0.5e-3 and e['inertia_rel'] <= 1e-2, e
    # the offset in the recorded stream's own sign (before the flip)
    assert out['bias']['force'] == pytest.approx([1, 2, -1], abs=0.05)
    # the same recording with the sign given: the same answer
    given = _json(reaction_bag, '--wrench-sign', 'reaction')
    assert given['wrench_sign'] == -1 and given['mass'] == pytest.approx(out['mass'], rel=1e-9)
    assert _json(reaction_bag, '--reaction')['mass'] == pytest.approx(out['mass'], rel=1e-9)


def test_a_zeroed_conventional_sensor_keeps_its_sign():
    out = _json(REPO / 'bags' / 'payload_noisy')
    assert out['wrench_sign'] == 1 and out['error']['mass_rel'] <= 1e-3


def test_a_forced_wrong_sign_never_gives_a_small_consistent_mass(reaction_bag):
    # the H > 0 projection of a least-squares mass of -2 kg is a tiny mass: never report it
    # as identified; the fit fails and names the sign (as test_fit.py's misuses)
    proc = run_cli('fayet_identify', str(reaction_bag), '--json', '--wrench-sign', 'body')
    assert proc.returncode == 3, proc.stderr  # an estimate printed, not to be used
    out = json.loads(proc.stdout)
    assert out['wrench_sign'] == 1
    assert out['unconstrained']['pseudo_inertia'][3][3] < -1.9
    _misfit(out, 'sign')
    assert 'reports the reaction' in proc.stderr, proc.stderr


def test_a_cutoff_above_nyquist_is_refused():
    proc = run_cli('fayet_identify', str(REPO / 'bags' / 'payload_noisy'), '--cutoff', '600')
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith('error: ') and '600 Hz' in lines[0] and '80 Hz' in lines[0]


def test_a_closed_pipe_is_not_an_error():
    # `fayet_identify BAG | head -1`: the reader quits early
    identify = script('fayet_identify')
    proc = subprocess.run(f'{identify} {REPO / "bags" / "payload_noisy"} | head -1',
                          shell=True, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.stdout.startswith('topics'), proc.stdout
    assert proc.stderr == '', proc.stderr
