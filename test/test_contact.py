"""The causal compensated wrench (fayet_ros.pipeline.contact) against the simulator's
Newton-Euler: the contact it returns is the injected one, and what it returns at a wrench's
stamp does not change when later poses come."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
import pytest

from fayet_ros import sim
from fayet_ros.core.fayet import gamma
from fayet_ros.pipeline.contact import MIN_WINDOW, ContactCompensator
from fayet_ros.sim.dynamics import inverse_dynamics
from fayet_ros.sim.motions import SumOfSines
from fayet_ros.sim.recording import STAMP_ORIGIN_NS

NS = 1_000_000_000
GRAVITY = np.array([0.0, 0.0, -9.81])
POSE_RATE = 1000.0
DELAY = 0.005
SENSOR = sim.Sensor(
    bias_force=(1.5, -0.7, 2.0), bias_torque=(0.05, 0.02, -0.03), reaction=True,
    stamp_offset=0.004,
)  # fmt: skip


def slow_motion(seed: int) -> SumOfSines:
    """A robot's excitation slowed down (up to 0.5 Hz): the lag of a few ms costs little."""
    return SumOfSines.robot_excitation(
        np.random.default_rng(seed), base_frequency=0.02, angle_amplitude=0.5
    )


def recording(
    seed: int, contacts: tuple[sim.Contact, ...] | None = None
) -> tuple[sim.Recording, tuple[sim.Contact, ...], SumOfSines]:
    motion = slow_motion(seed)
    rec = sim.record(
        sim.payload_body(), motion.sample, duration=20.0, pose_rate=POSE_RATE,
        wrench_rate=1000.0, wrench_offset=0.00037, gravity=GRAVITY,
        rng=np.random.default_rng(seed),
    )  # fmt: skip
    if contacts is None:
        contacts = sim.pushes(20.0, np.random.default_rng([seed, 1]))
    return sim.measured(sim.with_contacts(rec, contacts), SENSOR), contacts, motion


def true_Z(rec: sim.Recording) -> NDArray[np.float64]:
    """The true body and the sensor's bias, in the sign the sums take the wrench with
    (sign x recorded = true + sign x bias)."""
    sign = -1.0 if SENSOR.reaction else 1.0
    K = gamma(sign * np.array(SENSOR.bias_torque), sign * np.array(SENSOR.bias_force))
    return rec.truth.pseudo_inertia + K


def fed(rec: sim.Recording, comp: ContactCompensator, step: float = 0.01) -> NDArray:
    """The contact wrench of every wrench, computed as a node does: the poses up to each
    chunk's end in, then that chunk's wrenches (stamps on the pose clock)."""
    out = np.full((rec.wrench_stamps.size, 6), np.nan)
    p0 = w0 = 0
    sign = -1.0 if SENSOR.reaction else 1.0
    offset = -SENSOR.stamp_offset
    Z = true_Z(rec)
    for end in range(int(rec.pose_stamps[0]), int(rec.pose_stamps[-1]), int(step * NS)):
        p1 = int(np.searchsorted(rec.pose_stamps, end + int(step * NS)))
        w1 = int(np.searchsorted(rec.wrench_stamps + int(offset * NS), end + int(step * NS)))
        comp.add_poses(rec.pose_stamps[p0:p1], rec.positions[p0:p1], rec.quaternions[p0:p1])
        out[w0:w1] = comp.contact(
            rec.wrench_stamps[w0:w1], rec.forces[w0:w1], rec.torques[w0:w1], Z,
            sign=sign, time_offset=offset,
        )  # fmt: skip
        p0, w0 = p1, w1
    return out


def dynamic(body: sim.InertialParameters, motion: SumOfSines, t: NDArray) -> NDArray:
    """The dynamic part of the true wrench (Newton-Euler without gravity), (n, 6)."""
    force, torque = inverse_dynamics(body, motion.sample(t), np.zeros(3))
    return np.concatenate([force, torque], axis=1)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_the_contact_is_the_injected_one_under_the_true_body(seed: int) -> None:
    """Noise-free, the true body and bias, a reaction sensor with late stamps: contact =
    recorded - bias - model is the injected contact, up to what the causal fit cannot know.
    That error is bounded by the dynamic part's change over the lag (the fit's centre is
    DELAY before the newest pose, which is at most one pose interval old): L (d + h), L =
    max |d/dt dynamic|; and by the fit's truncation: a quartic through poses spanning W
    reproduces the second derivative up to about W^3 x the fifth, i.e. W^3 x max |d^3/dt^3
    dynamic|. Both from the simulator's Newton-Euler on a fine grid."""
    rec, contacts, motion = recording(seed)
    got = fed(rec, ContactCompensator(delay=DELAY, gravity=GRAVITY))
    ok = np.isfinite(got).all(axis=1)
    # every wrench gets one once the first fit has its poses
    t_w = (rec.wrench_stamps - SENSOR.stamp_offset * NS - STAMP_ORIGIN_NS) / NS
    assert ok[t_w > MIN_WINDOW + 0.05].all()
    F, M = sim.contact_wrench_at(contacts, (rec.wrench_stamps[ok] - rec.wrench_stamps[0]) / NS)
    # in the recorded stream's sign: a reaction sensor reports the contact negated
    err = got[ok] + np.concatenate([F, M], axis=1)

    h = 1.0 / POSE_RATE
    t = np.arange(0.0, 20.0, h)
    dyn = dynamic(rec.truth, motion, t)
    L1 = np.abs(np.diff(dyn, axis=0)).max(axis=0) / h
    L3 = np.abs(np.diff(dyn, 3, axis=0)).max(axis=0) / h**3
    tol = L1 * (DELAY + h) + L3 * MIN_WINDOW**3
    assert (tol[:3] < 0.05).all() and (tol[3:] < 0.005).all(), tol  # a test that can fail
    worst = np.abs(err).max(axis=0)
    assert (worst <= tol).all(), (worst, tol)
    # and the pushes (5-15 N) are all there, not a model that explains nothing
    assert np.abs(F).max() > 4.0


def test_a_wrong_sign_or_bias_is_far_from_the_injected_contact() -> None:
    """The same check fails when the estimate's sign or bias is wrong (the oracle sees it)."""
    # a push over the last half second (what it holds of poses given at once)
    push = sim.Contact(start=18.0, duration=2.5, force=(8.0, -4.0, 3.0))
    rec, contacts, _ = recording(0, (push,))
    comp = ContactCompensator(delay=DELAY, gravity=GRAVITY)
    comp.add_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    i = np.arange(rec.wrench_stamps.size - 600, rec.wrench_stamps.size - 100)
    F, _ = sim.contact_wrench_at(contacts, (rec.wrench_stamps[i] - rec.wrench_stamps[0]) / NS)
    args = rec.wrench_stamps[i], rec.forces[i], rec.torques[i]
    right = comp.contact(*args, true_Z(rec), sign=-1.0, time_offset=-SENSOR.stamp_offset)
    flipped = comp.contact(*args, true_Z(rec), sign=1.0, time_offset=-SENSOR.stamp_offset)
    unbiased = comp.contact(
        *args, rec.truth.pseudo_inertia, sign=-1.0, time_offset=-SENSOR.stamp_offset
    )
    assert np.abs(right[:, :3] + F).max() < 0.05  # the reaction sensor's sign
    assert np.abs(flipped[:, :3] + F).max() > 5.0
    assert np.abs(unbiased[:, :3] + F).max() > 1.0


def test_what_a_wrench_gets_does_not_change_with_later_poses() -> None:
    """Causal: the contact at a wrench's stamp from the poses up to it equals the one
    computed after all the poses came (and after wild ones later than it)."""
    rec = sim.record(
        sim.payload_body(), slow_motion(1).sample, duration=5.0, pose_rate=200.0,
        wrench_rate=1000.0, wrench_offset=0.00037, gravity=GRAVITY, noise=sim.NOISY,
        rng=np.random.default_rng(5),
    )  # fmt: skip
    Z = rec.truth.pseudo_inertia
    step = np.full((rec.wrench_stamps.size, 6), np.nan)
    comp = ContactCompensator(delay=0.02, gravity=GRAVITY)
    p0 = 0
    for w in range(rec.wrench_stamps.size):  # each wrench as soon as its pose came
        p1 = int(np.searchsorted(rec.pose_stamps, rec.wrench_stamps[w], 'right'))
        comp.add_poses(rec.pose_stamps[p0:p1], rec.positions[p0:p1], rec.quaternions[p0:p1])
        p0 = p1
        step[w] = comp.contact(
            rec.wrench_stamps[w : w + 1], rec.forces[w : w + 1], rec.torques[w : w + 1], Z
        )[0]
    later = ContactCompensator(delay=0.02, gravity=GRAVITY)
    later.add_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    wild = rec.pose_stamps[-1] + np.arange(1, 4) * 5_000_000
    later.add_poses(wild, np.full((3, 3), 10.0), np.tile([0.0, 1.0, 0.0, 0.0], (3, 1)))
    keep = rec.wrench_stamps > rec.pose_stamps[-1] - NS // 2  # what both still hold
    at_once = later.contact(rec.wrench_stamps[keep], rec.forces[keep], rec.torques[keep], Z)
    assert np.isfinite(step[keep]).all()
    np.testing.assert_allclose(at_once, step[keep], rtol=1e-12, atol=1e-12)
