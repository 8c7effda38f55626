"""Light tools held at one end and tools of several materials (:data:`TOOLS`): their true
bodies, their shapes as meshes, and the uniform-density body a mesh prior would give."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.inertia import InertialParameters, box, composite, cylinder

__all__ = ['Part', 'Tool', 'TOOLS', 'light_tool_body', 'needle_file_body']


def light_tool_body() -> InertialParameters:
    """A light, slender tool: 10 g, 0.15 x 0.02 x 0.001 m, gripped 2 cm from one end."""
    return box(0.010, [0.15, 0.02, 0.001], center=[0.055, 0.0, 0.01])


def needle_file_body() -> InertialParameters:
    """A 20 g needle file, 0.16 x 0.006 x 0.0025 m of steel, held near its tang."""
    return box(0.020, [0.16, 0.006, 0.0025], center=[0.06, 0.0, 0.012])


@dataclass(frozen=True)
class Part:
    """A homogeneous part of a tool: a box of edges ``size`` (m) or, with ``radius``, a
    cylinder of that radius and length ``size[0]`` along the B axis ``axis`` (0, 1, 2),
    centred at ``center`` (B, m), of ``density`` [kg/m^3]."""

    size: tuple[float, float, float]
    center: tuple[float, float, float]
    density: float
    radius: float = 0.0
    axis: int = 2

    @property
    def volume(self) -> float:
        if self.radius > 0:
            return float(np.pi * self.radius**2 * self.size[0])
        return float(np.prod(self.size))

    def _rotation(self) -> NDArray[np.float64]:
        # the cylinder's own z along B's axis
        return np.eye(3)[:, [(self.axis + 1) % 3, (self.axis + 2) % 3, self.axis]]

    def body(self, density: float | None = None) -> InertialParameters:
        """The part as a rigid body (at its own density, or at ``density``)."""
        m = (self.density if density is None else density) * self.volume
        if self.radius > 0:
            return cylinder(
                m, self.radius, self.size[0], center=self.center, rotation=self._rotation()
            )
        return box(m, self.size, center=self.center)

    def mesh(self, sections: int = 48) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """A closed triangle mesh of the part, outward normals (a cylinder as a prism of
        ``sections`` sides, of the cylinder's cross-section area)."""
        c = np.asarray(self.center, dtype=np.float64)
        if self.radius <= 0:
            corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
            V = c + 0.5 * corners * np.asarray(self.size)
            F = np.array([
                [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
            ])  # fmt: skip
            return V, F
        n = sections
        # the polygon's area equals the circle's: r' = r sqrt(2 pi / (n sin(2 pi / n)))
        r = self.radius * np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
        a = 2 * np.pi * np.arange(n) / n
        h = 0.5 * self.size[0]
        ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        local = np.concatenate([
            np.c_[ring, np.full(n, -h)], np.c_[ring, np.full(n, h)], [[0, 0, -h], [0, 0, h]]
        ])  # fmt: skip
        V = c + local @ self._rotation().T
        i = np.arange(n)
        j = (i + 1) % n
        F = np.concatenate([
            np.c_[i, j, n + j], np.c_[i, n + j, n + i],  # sides
            np.c_[np.full(n, 2 * n), j, i],  # bottom (z = -h), facing -z
            np.c_[np.full(n, 2 * n + 1), n + i, n + j],  # top, facing +z
        ])  # fmt: skip
        return V, F


@dataclass(frozen=True)
class Tool:
    """A tool made of homogeneous parts that do not overlap (a multi-material tool when their
    densities differ); B is the gripper's frame."""

    name: str
    parts: tuple[Part, ...]

    @property
    def body(self) -> InertialParameters:
        """The true body: each part at its own density."""
        return composite(*(p.body() for p in self.parts))

    @property
    def uniform(self) -> InertialParameters:
        """The same shape at one uniform density and the same mass (what a mesh prior at
        uniform density, scaled to the mass, is)."""
        body = self.body
        density = body.mass / sum(p.volume for p in self.parts)
        return composite(*(p.body(density) for p in self.parts))

    @property
    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(min, max) corners of the tool's axis-aligned box in B [m]."""
        V = np.concatenate([p.mesh()[0] for p in self.parts])
        return V.min(axis=0), V.max(axis=0)

    def mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The parts' meshes joined into one closed mesh (vertices, triangles)."""
        Vs, Fs, offset = [], [], 0
        for p in self.parts:
            V, F = p.mesh()
            Vs.append(V)
            Fs.append(F + offset)
            offset += len(V)
        return np.concatenate(Vs), np.concatenate(Fs)


#: Densities [kg/m^3]
_STEEL, _ALU, _WOOD, _PLASTIC, _RUBBER = 7850.0, 2700.0, 700.0, 1200.0, 1100.0


#: Light, slender tools, held at one end (B: the gripper), and multi-material tools whose
#: uniform-density prior is wrong (by how much: ``bench/bench_priors.py``).
TOOLS = (
    Tool('ruler', (Part((0.15, 0.025, 0.002), (0.065, 0.0, 0.005), _PLASTIC),)),
    Tool('needle_file', (Part((0.16, 0.006, 0.0025), (0.06, 0.0, 0.012), _STEEL),)),
    Tool(
        'allen_key',
        (
            Part((0.10, 0.0, 0.0), (0.04, 0.0, 0.01), _STEEL, radius=0.0063, axis=0),
            Part((0.035, 0.0, 0.0), (0.0963, 0.0, 0.0337), _STEEL, radius=0.0063, axis=2),
        ),
    ),  # fmt: skip
    Tool('spatula', (Part((0.20, 0.03, 0.002), (0.09, 0.0, 0.01), _STEEL),)),
    Tool(
        'screwdriver',
        (
            Part((0.09, 0.0, 0.0), (0.025, 0.0, 0.0), _PLASTIC, radius=0.012, axis=0),
            Part((0.10, 0.0, 0.0), (0.12, 0.0, 0.0), _ALU, radius=0.003, axis=0),
        ),
    ),  # fmt: skip
    Tool(
        'putty_knife',
        (
            Part((0.10, 0.022, 0.016), (0.03, 0.0, 0.0), _PLASTIC),
            Part((0.15, 0.03, 0.002), (0.155, 0.0, 0.0), _ALU),
        ),
    ),  # fmt: skip
    Tool(
        'mallet',
        (
            Part((0.22, 0.0, 0.0), (0.08, 0.0, 0.0), _WOOD, radius=0.012, axis=0),
            Part((0.08, 0.0, 0.0), (0.215, 0.0, 0.0), _RUBBER, radius=0.022, axis=1),
        ),
    ),  # fmt: skip
    Tool(
        'brush',
        (
            Part((0.16, 0.0, 0.0), (0.06, 0.0, 0.0), _WOOD, radius=0.007, axis=0),
            Part((0.02, 0.022, 0.008), (0.15, 0.0, 0.0), _ALU),
            Part((0.04, 0.022, 0.008), (0.18, 0.0, 0.0), 300.0),
        ),
    ),  # fmt: skip
)
