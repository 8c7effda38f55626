"""Priors from files: meshes and point clouds (PLY, STL, OBJ), URDF ``<inertial>`` elements
and the JSON of an earlier run, turned into the :mod:`fayet_ros.core.priors` settings.

- :func:`read_shape`: the points of a mesh or a point cloud (body frame, metres) ->
  :class:`~fayet_ros.core.priors.Bounds` (their minimum-volume ellipsoid and axis-aligned box)
- :func:`read_prior`: a prior body -> :class:`~fayet_ros.core.priors.PriorBody`: a closed mesh
  at uniform density (scaled to the identified mass), a URDF link's ``<inertial>`` (as
  given, read by :func:`fayet_ros.robot.urdf.link_inertials`), or an earlier
  ``fayet_identify --json`` (its ``pseudo_inertia``, as given)

Meshes are read with trimesh (imported here only, when a mesh is read: its import is slow);
its loaders cover the three formats, binary and ASCII. Duplicate vertices are merged here
(:func:`merge_vertices`, to trimesh's tolerance, in less memory than trimesh's own
processing) so that a closed STL is recognised as closed; a file too large
for the memory is a PriorError too. The pseudo-inertia itself is computed
by :func:`fayet_ros.core.geometry.mesh_pseudo_inertia` (exact for the polyhedron). Every failure
is a :class:`~fayet_ros.core.priors.PriorError` that says which file and why.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
import gc
import json
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.geometry import bounds_of_points, mesh_pseudo_inertia, open_edges
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.priors import Bounds, Prior, PriorBody, PriorError
from fayet_ros.errors import one_line
from fayet_ros.robot.model import RobotError
from fayet_ros.robot.urdf import link_inertials

__all__ = [
    'MESH_SUFFIXES',
    'read_shape',
    'read_prior',
    'read_mesh',
    'merge_vertices',
    'write_mesh',
    'parse_prior_weight',
    'build_prior',
]

#: File name endings read as meshes or point clouds.
MESH_SUFFIXES = ('.stl', '.ply', '.obj')


def _suffix(path: str) -> str:
    return os.path.splitext(path)[1].lower()


@contextmanager
def _in_memory(path: str) -> Iterator[None]:
    """A file too large for the memory here is a bad input (one line), not a crash."""
    try:
        yield
    except MemoryError as err:
        detail = str(err) or 'out of memory'
        raise PriorError(f'{path!r} is too large to read in the memory here ({detail})') from None


def _loaded(path: str) -> Any:
    """trimesh's object for the file (a Trimesh, a PointCloud, or a Scene of them), as read
    (its vertices merged by :func:`_geometry`)."""
    if not os.path.isfile(path):
        raise PriorError(f'no such file {path!r}')
    if _suffix(path) not in MESH_SUFFIXES:
        raise PriorError(
            f'{path!r}: expected a mesh or point cloud ({", ".join(MESH_SUFFIXES)}), '
            f'got {_suffix(path) or "no suffix"}'
        )
    import trimesh  # only here: a mesh is being read

    try:
        return trimesh.load(path, force=None, process=False)
    except MemoryError:
        raise
    except Exception as err:  # noqa: BLE001 - whatever the loader raises, the file is bad
        raise PriorError(f'{path!r} does not load as a mesh: {err}') from err


def _geometry(path: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The file's points (n, 3) and triangles (m, 3; none for a point cloud), a scene's
    geometry joined in the scene's frame, merged by :func:`merge_vertices`."""
    import trimesh

    obj = _loaded(path)
    parts = obj.dump() if isinstance(obj, trimesh.Scene) else [obj]
    points: list[NDArray[np.float64]] = []
    triangles: list[NDArray[np.int64]] = []
    offset = 0
    while parts:
        g = parts.pop(0)
        V = np.asarray(getattr(g, 'vertices', np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        F = np.asarray(g.faces if isinstance(g, trimesh.Trimesh) else np.zeros((0, 3)))
        F = F.astype(np.int64, copy=False).reshape(-1, 3)
        points.append(V)
        triangles.append(F + offset if offset else F)
        offset += len(V)
        del g
    del obj
    gc.collect()  # trimesh's objects hold their caches in reference cycles: free them now
    if len(points) == 1:
        V, F = points.pop(), triangles.pop()
    else:
        V = np.concatenate(points or [np.zeros((0, 3))])
        F = np.concatenate(triangles or [np.zeros((0, 3), np.int64)])
    del points, triangles
    return merge_vertices(V, F)


def merge_vertices(
    vertices: NDArray[np.float64], faces: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The vertices that round to the same multiple of 1e-8 made one (trimesh's merge
    tolerance; an STL repeats each vertex in every triangle), the non-finite ones dropped
    with their triangles, and, when there are triangles, the vertices none uses (as
    trimesh's processing does). One lexicographic sort: its memory is a few copies of the
    vertices, not of the mesh."""
    V, F = vertices, faces
    keep = np.asarray(np.isfinite(V).all(axis=1))
    if F.size:
        if not keep.all():
            F = F[keep[F].all(axis=1)]
        keep = np.zeros(len(V), bool)
        keep[F] = True
    if not keep.all():
        index = np.cumsum(keep) - 1
        V, F = V[keep], index[F]
    if not len(V):
        return V, F
    key = np.round(V * 1e8).astype(np.int64)
    order = np.lexsort(key.T[::-1])
    first = np.zeros(len(order), bool)  # the first of each run of equal keys in that order
    first[0] = True
    for column in key.T:
        sorted_column = column[order]
        first[1:] |= sorted_column[1:] != sorted_column[:-1]
    del key, sorted_column
    group = np.cumsum(first) - 1
    inverse = np.empty_like(group)
    inverse[order] = group
    return V[order[first]], inverse[F]


def read_mesh(path: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (n, 3) [m] and triangles (m, 3) of a mesh file (a scene's meshes joined)."""
    with _in_memory(path):
        V, F = _geometry(path)
        if len(F) == 0:
            raise PriorError(
                f'{path!r} has no triangles (a point cloud?): a prior body needs a mesh'
            )
        holes = open_edges(F)
    if holes:
        raise PriorError(
            f'{path!r} is not a closed, consistently oriented surface ({holes} of the edges of '
            f'its {len(F)} triangles are open): a uniform-density prior needs a closed '
            'mesh; use it as --shape instead'
        )
    return V, F


def write_mesh(path: str, vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> None:
    """Write a triangle mesh (the format from the suffix: STL, PLY or OBJ)."""
    import trimesh

    trimesh.Trimesh(vertices=vertices, faces=faces, process=False).export(path)


def read_shape(path: str) -> Bounds:
    """The bounding conditions of a shape file: the minimum-volume ellipsoid of its points
    (a mesh's vertices or a point cloud) and their axis-aligned box (body frame)."""
    with _in_memory(path):
        return _read_shape(path)


def _read_shape(path: str) -> Bounds:
    P, _ = _geometry(path)
    try:
        return bounds_of_points(P, source=f'shape {path}: {len(P)} points')
    except PriorError as err:
        raise PriorError(f'{path!r}: {err}') from None


def read_prior(path: str) -> PriorBody:
    """A prior body from a mesh (uniform density, scaled to the identified mass), a URDF
    (the one link with an ``<inertial>``, or ``FILE.urdf#LINK``) or an earlier run's JSON."""
    path, _, link = path.partition('#')
    suffix = _suffix(path)
    if suffix in MESH_SUFFIXES:
        V, F = read_mesh(path)
        with _in_memory(path):
            H = mesh_pseudo_inertia(V, F)
        return PriorBody(tuple(H.ravel().tolist()), True, 'mesh', path)
    if not os.path.isfile(path):
        raise PriorError(f'no such file {path!r}')
    if suffix in ('.urdf', '.xml'):
        return _urdf_prior(path, link)
    if suffix == '.json':
        return _json_prior(path)
    raise PriorError(
        f'{path!r}: expected a mesh ({", ".join(MESH_SUFFIXES)}), a URDF (.urdf) or the JSON '
        f'of an earlier run (.json), got {suffix or "no suffix"}'
    )


def _urdf_prior(path: str, link: str) -> PriorBody:
    try:
        with open(path, encoding='utf-8') as f:
            inertials = link_inertials(f.read(), source=repr(path))
    except (OSError, UnicodeDecodeError) as err:
        raise PriorError(f'cannot read {path!r}: {one_line(err)}') from None
    except RobotError as err:
        raise PriorError(str(err)) from None
    names = [name for name in inertials if not link or name == link]
    if link and not names:
        raise PriorError(f'{path!r}: no link {link!r} with an <inertial>')
    if len(names) != 1:
        raise PriorError(
            f'{path!r}: expected one link with an <inertial>, got {len(names)} '
            f'({", ".join(names) or "none"}); choose one as FILE.urdf#LINK'
        )
    return PriorBody.of(inertials[names[0]], kind='urdf', source=f'{path} link {names[0]}')


def _json_prior(path: str) -> PriorBody:
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        raise PriorError(f'{path!r} is not readable JSON: {err}') from None
    if not isinstance(data, dict):
        raise PriorError(f'{path!r}: expected a JSON object, got {type(data).__name__}')
    H = data.get('pseudo_inertia')
    if H is None and all(data.get(k) is not None for k in ('mass', 'com', 'inertia')):
        try:
            H = InertialParameters(data['mass'], data['com'], data['inertia']).pseudo_inertia
        except (ValueError, TypeError) as err:
            raise PriorError(f'{path!r}: mass, com, inertia do not make a body: {err}') from None
    if H is None:
        raise PriorError(
            f'{path!r}: expected the JSON of fayet_identify (pseudo_inertia, or mass, com and '
            'inertia), found neither'
        )
    try:
        values = np.asarray(H, dtype=np.float64)
    except (ValueError, TypeError):
        values = np.zeros(0)
    if values.shape != (4, 4):
        raise PriorError(f'{path!r}: expected pseudo_inertia 4x4, got shape {values.shape}')
    return PriorBody(tuple(values.ravel().tolist()), False, 'json', path)


def parse_prior_weight(value: object) -> float | None:
    """``auto`` -> None (chosen from the data by the evidence), else a number > 0."""
    if isinstance(value, str) and value.strip() == 'auto':
        return None
    try:
        weight = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        weight = float('nan')
    if isinstance(value, bool) or not (np.isfinite(weight) and weight > 0):
        raise PriorError(f'Expected a prior weight W > 0 or auto, got {value!r}.')
    return weight


def build_prior(
    *,
    bounding_box: Sequence[float] | None = None,
    bounding_ellipsoid: Sequence[float] | None = None,
    shape_file: str = '',
    prior_file: str = '',
    prior_weight: object = 'auto',
) -> Prior | None:
    """The :class:`~fayet_ros.core.priors.Prior` of the options (``fayet_identify``) or the
    parameters (``fayet_node``), the files read; None when nothing is given.

    ``bounding_box``: XMIN YMIN ZMIN XMAX YMAX ZMAX; ``bounding_ellipsoid``: CX CY CZ AX AY AZ
    (centre and semi-axes, axis-aligned); ``shape_file``: a mesh or point cloud;
    ``prior_file``: a prior body (:func:`read_prior`); ``prior_weight``: W > 0 or 'auto'."""
    parts = []
    if bounding_box is not None and len(bounding_box):
        if len(bounding_box) != 6:
            raise PriorError(
                'Expected a bounding box as 6 numbers (min x y z, max x y z), got '
                f'{list(bounding_box)}.'
            )
        lo, hi = list(bounding_box[:3]), list(bounding_box[3:])
        parts.append(Bounds.box(lo, hi, source=f'box {lo} .. {hi}'))
    if bounding_ellipsoid is not None and len(bounding_ellipsoid):
        values = np.asarray(bounding_ellipsoid, dtype=np.float64)
        if values.shape != (6,) or not np.all(values[3:] > 0):
            raise PriorError(
                'Expected a bounding ellipsoid as centre x y z and semi-axes > 0, got '
                f'{values.tolist()}.'
            )
        c, axes = values[:3], values[3:]
        parts.append(
            Bounds.ellipsoid(
                c,
                np.diag(1.0 / axes**2),
                source=f'ellipsoid at {c.tolist()}, semi-axes {axes.tolist()}',
            )
        )
    if shape_file:
        parts.append(read_shape(shape_file))
    bounds = None
    for b in parts:
        bounds = b if bounds is None else bounds.join(b)
    body = read_prior(prior_file) if prior_file else None
    weight = parse_prior_weight(prior_weight)
    if body is None and weight is not None:
        raise PriorError('Expected a prior body with a prior weight, got a weight alone.')
    if bounds is None and body is None:
        return None
    return Prior(bounds=bounds, body=body, weight=weight)
