"""A URDF ``<inertial>`` as a prior body (``--prior FILE.urdf[#LINK]``): the inertia turned
from the inertial's own axes (``<origin rpy>``) into the link's, a lone ``<link>`` as
``fayet_identify --format urdf`` writes it, and the errors that name the file."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.core.priors import PriorError
from fayet_ros.pipeline.prior_files import read_prior
from fayet_ros.report.export import urdf_link

RPY = (0.4, -0.7, 1.9)
XYZ = (0.03, -0.02, 0.11)
# in the inertial's own axes: a consistent inertia with products of inertia
I_OWN = np.array([[0.021, 0.002, -0.001], [0.002, 0.016, 0.0015], [-0.001, 0.0015, 0.012]])


def _inertial(mass: float, xyz: tuple, rpy: tuple, inertia: np.ndarray) -> str:
    keys = {'ixx': (0, 0), 'ixy': (0, 1), 'ixz': (0, 2), 'iyy': (1, 1), 'iyz': (1, 2),
            'izz': (2, 2)}  # fmt: skip
    values = ' '.join(f'{k}="{float(inertia[i, j])!r}"' for k, (i, j) in keys.items())
    return (
        f'<inertial><origin xyz="{" ".join(map(repr, xyz))}" rpy="{" ".join(map(repr, rpy))}"/>'
        f'<mass value="{mass!r}"/><inertia {values}/></inertial>'
    )


def _robot(tmp_path, links: str, name: str = 'tool.urdf') -> str:
    path = tmp_path / name
    path.write_text(
        '<?xml version="1.0"?>\n<robot name="tool">'
        f'{links}<joint name="j" type="fixed"><parent link="flange"/><child link="tool"/>'
        '</joint></robot>\n'
    )
    return str(path)


def test_inertial_with_rpy_is_turned_into_the_link_axes(tmp_path):
    path = _robot(tmp_path, '<link name="flange"/>'
                  f'<link name="tool">{_inertial(1.3, XYZ, RPY, I_OWN)}</link>')  # fmt: skip
    prior = read_prior(path)
    # URDF rpy: fixed axes x, then y, then z (R = Rz Ry Rx), by scipy
    R = Rotation.from_euler('xyz', RPY).as_matrix()
    expected = InertialParameters(1.3, np.array(XYZ), R @ I_OWN @ R.T).pseudo_inertia
    assert prior.kind == 'urdf' and prior.source == f'{path} link tool'
    assert not prior.scale_to_mass
    np.testing.assert_allclose(prior.H, expected, rtol=0, atol=1e-15)
    # rpy matters: without it the prior would be another body
    assert np.abs(prior.H[:3, :3] - InertialParameters(1.3, np.array(XYZ), I_OWN)
                  .pseudo_inertia[:3, :3]).max() > 1e-3  # fmt: skip


def test_a_lone_link_as_fayet_identify_writes_it(tmp_path):
    body = box(0.8, [0.1, 0.04, 0.25], center=np.array([0.01, 0.0, 0.07]))
    path = tmp_path / 'payload.urdf'
    path.write_text(urdf_link(body, 'payload') + '\n')
    prior = read_prior(str(path))
    np.testing.assert_allclose(prior.H, body.pseudo_inertia, rtol=1e-15, atol=1e-18)
    assert prior.source == f'{path} link payload'


def test_the_link_chosen_with_a_fragment(tmp_path):
    a = _inertial(1.0, (0.0, 0.0, 0.1), (0.0, 0.0, 0.0), I_OWN)
    b = _inertial(2.5, XYZ, RPY, 2 * I_OWN)
    path = _robot(tmp_path, f'<link name="flange">{a}</link><link name="tool">{b}</link>')
    with pytest.raises(PriorError, match=r'expected one link with an <inertial>, got 2 '
                       r'\(flange, tool\); choose one as FILE.urdf#LINK'):  # fmt: skip
        read_prior(path)
    assert read_prior(path + '#tool').H[3, 3] == 2.5
    assert read_prior(path + '#flange').H[3, 3] == 1.0
    with pytest.raises(PriorError, match=r"no link 'gripper' with an <inertial>"):
        read_prior(path + '#gripper')


@pytest.mark.parametrize(
    ('text', 'words'),
    [
        ('<robot name="r"><link name="a"', 'not a valid URDF'),
        ('<robot name="r"><link name="a"/></robot>', 'got 0 (none)'),
        (f'<robot name="r"><link name="a">{_inertial(0.0, XYZ, RPY, I_OWN)}</link></robot>',
         "link 'a' <inertial>: expected a mass > 0, got 0.0"),
        (f'<robot name="r"><link name="a">{_inertial(1.0, XYZ, RPY, np.full((3, 3), np.nan))}'
         '</link></robot>', 'expected finite numbers in <inertia>'),
    ],
)  # fmt: skip
def test_errors_name_the_file(tmp_path, text, words):
    path = tmp_path / 'bad.urdf'
    path.write_text(text)
    with pytest.raises(PriorError, match='bad.urdf') as err:
        read_prior(str(path))
    assert words in str(err.value)
    assert '\n' not in str(err.value)
