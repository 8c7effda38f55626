"""fayet_node's ~/markers over DDS: the shapes of each estimate (the COM, the equivalent
uniform box, the COM's ±2σ ellipsoid) in the estimate's frame, latched, and deleted when the
estimate is withdrawn."""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from test_node import LATCHED, NOISY_BAG, Harness, load_bag, parameters_of  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from fayet_ros.core.inertia import box  # noqa: E402
from fayet_ros.core.layout import Layout  # noqa: E402
from fayet_ros.core.rotations import quaternion_to_matrix  # noqa: E402
from fayet_ros.core.uncertainty import derived_jacobian  # noqa: E402
from fayet_ros.report.markers import box_edges, com_jacobian  # noqa: E402

pytestmark = pytest.mark.ros


def test_the_com_jacobian_is_that_of_the_central_differences() -> None:
    # the ellipsoid's covariance maps through d c / d x, exact here; the reference: the
    # uncertainty's central differences of (m, c, I_G)
    rng = np.random.default_rng(4)
    for bias in (False, True):
        layout = Layout(bias=bias)
        for _ in range(20):
            body = box(
                rng.uniform(0.05, 20.0), rng.uniform(0.02, 0.5, 3), center=rng.normal(0, 0.2, 3)
            )
            x = np.concatenate(
                [layout.pack(body.pseudo_inertia)[:10], rng.normal(size=layout.n - 10)]
            )
            reference = derived_jacobian(x)[1:4]
            np.testing.assert_allclose(
                com_jacobian(x), reference, rtol=1e-6, atol=1e-7 * np.abs(reference).max()
            )


def _by_ns(msg: MarkerArray) -> dict[str, Marker]:
    return {m.ns: m for m in msg.markers}


def test_markers_show_each_estimate_and_go_when_it_is_withdrawn() -> None:
    noisy = load_bag(NOISY_BAG)
    h = Harness(flush_after=0.3)
    try:
        got: list[MarkerArray] = []
        h.client.create_subscription(MarkerArray, 'fayet_node/markers', got.append, LATCHED)
        h.feed(noisy, stop=14.0)
        h.spin_until(lambda: bool(h.estimates) and bool(got), 10.0, 'an estimate and markers')
        h.spin_until(lambda: len(got) >= len(h.matrices), 5.0, 'markers of every estimate')
        est = parameters_of(h.estimates[-1])
        m = _by_ns(got[-1])
        assert sorted(m) == ['com', 'com_2sigma', 'inertia_box']
        assert all(x.id == 0 and x.action == Marker.ADD for x in m.values())
        assert {x.header.frame_id for x in m.values()} == {h.estimates[-1].header.frame_id}
        assert m['com'].type == Marker.SPHERE and m['inertia_box'].type == Marker.CUBE
        # the last markers are those of the last estimate: the COM, and a box of its mass
        # with its moments about the COM
        for x in m.values():
            p = x.pose.position
            np.testing.assert_allclose([p.x, p.y, p.z], est.com, atol=1e-9)
        cube = m['inertia_box']
        o = cube.pose.orientation
        R = quaternion_to_matrix([o.x, o.y, o.z, o.w])
        again = box(est.mass, [cube.scale.x, cube.scale.y, cube.scale.z], center=est.com,
                    rotation=R)  # fmt: skip
        np.testing.assert_allclose(again.inertia, est.inertia, atol=1e-9)
        edges, boxable = box_edges(noisy.truth.mass, np.linalg.eigvalsh(noisy.truth.inertia))
        assert boxable
        np.testing.assert_allclose(np.sort([cube.scale.x, cube.scale.y, cube.scale.z]),
                                   np.sort(edges), rtol=0.02)  # fmt: skip
        # identified: green; the ellipsoid small against the body (COM known to ~0.1 mm)
        assert (cube.color.g, cube.color.r) == pytest.approx((0.8, 0.2))
        ell = m['com_2sigma']
        assert 0 < max(ell.scale.x, ell.scale.y, ell.scale.z) < 0.005
        # withdrawn (a reset): a late subscriber gets the DELETE of each
        response = h.call(h.reset_client, Trigger.Request(), '~/reset')
        assert response.success
        late: list[MarkerArray] = []
        h.client.create_subscription(MarkerArray, 'fayet_node/markers', late.append, LATCHED)
        h.spin_until(lambda: bool(late), 5.0, 'the latched markers for a late subscriber')
        gone = _by_ns(late[-1])
        assert sorted(gone) == ['com', 'com_2sigma', 'inertia_box']
        assert all(x.action == Marker.DELETE and x.id == 0 for x in gone.values())
    finally:
        h.close()
