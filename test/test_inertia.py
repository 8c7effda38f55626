from __future__ import annotations

import numpy as np
import pytest

from fayet_ros.core import inertia
from fayet_ros.preprocess.preprocessor import rotation_vector_to_matrix


def test_paper_parallelepiped_pseudo_inertia():
    # the paper's section 5: 0.8 kg, edges 0.4, 0.3, 0.5 m, reference point A at a corner
    body = inertia.box(0.8, [0.4, 0.3, 0.5], center=[0.2, 0.15, 0.25])
    H = body.pseudo_inertia
    expected = np.array(
        [
            [0.8 * 0.16 / 3, 0.8 * 0.12 / 4, 0.8 * 0.20 / 4, 0.16],
            [0.8 * 0.12 / 4, 0.8 * 0.09 / 3, 0.8 * 0.15 / 4, 0.12],
            [0.8 * 0.20 / 4, 0.8 * 0.15 / 4, 0.8 * 0.25 / 3, 0.20],
            [0.16, 0.12, 0.20, 0.8],
        ]
    )
    np.testing.assert_allclose(H, expected, rtol=0, atol=1e-15)
    # the paper's central inertia (with the third moment's typo corrected, docs/method.md §4.2)
    np.testing.assert_allclose(
        body.inertia, np.diag([0.022667, 0.027333, 0.016667]), rtol=0, atol=1e-6
    )


def test_round_trip_and_poinsot():
    rng = np.random.default_rng(3)
    R = rotation_vector_to_matrix(rng.normal(size=3))
    body = inertia.box(1.3, [0.2, 0.05, 0.1], center=[0.03, -0.1, 0.2], rotation=R)
    back = inertia.from_pseudo_inertia(body.pseudo_inertia)
    assert back.mass == pytest.approx(body.mass, rel=1e-15)
    np.testing.assert_allclose(back.com, body.com, rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.inertia, body.inertia, rtol=0, atol=1e-15)
    I_A = body.inertia_about_origin
    np.testing.assert_allclose(
        inertia.inertia_from_poinsot(inertia.poinsot_from_inertia(I_A)), I_A, atol=1e-15
    )


def test_point_masses_match_integral_definition():
    # H = Σ m_k [r_k; 1][r_k; 1]^T for point masses (seed, section 2)
    rng = np.random.default_rng(4)
    r = rng.normal(size=(5, 3))
    m = rng.uniform(0.1, 1.0, size=5)
    H_int = sum(mk * np.outer(np.r_[rk, 1], np.r_[rk, 1]) for mk, rk in zip(m, r, strict=True))
    c = (m[:, None] * r).sum(0) / m.sum()
    I_G = sum(
        mk * ((rk - c) @ (rk - c) * np.eye(3) - np.outer(rk - c, rk - c))
        for mk, rk in zip(m, r, strict=True)
    )
    np.testing.assert_allclose(inertia.pseudo_inertia(m.sum(), c, I_G), H_int, atol=1e-13)


def test_composite_and_cylinder():
    # two half-cylinders stacked along z make one cylinder
    whole = inertia.cylinder(2.0, 0.1, 0.4)
    top = inertia.cylinder(1.0, 0.1, 0.2, center=[0, 0, 0.1])
    bottom = inertia.cylinder(1.0, 0.1, 0.2, center=[0, 0, -0.1])
    both = inertia.composite(top, bottom)
    np.testing.assert_allclose(both.inertia, whole.inertia, atol=1e-15)
    np.testing.assert_allclose(both.com, 0.0, atol=1e-16)


def test_consistency_checks():
    body = inertia.box(0.5, [0.1, 0.2, 0.3])
    assert inertia.check_consistency(body.pseudo_inertia).consistent
    # a negative mass and a tensor violating the triangle inequality are caught
    H = body.pseudo_inertia.copy()
    H[3, 3] = -0.5
    assert not inertia.check_consistency(H).positive_definite
    bad = inertia.InertialParameters(1.0, np.zeros(3), np.diag([0.01, 0.01, 0.05]))
    report = inertia.check_consistency(bad.pseudo_inertia)
    assert not report.triangle and not report.positive_definite
    with pytest.raises(ValueError, match='shape'):
        inertia.InertialParameters(1.0, [0, 0], np.eye(3))
