"""Large meshes as ``--prior`` and ``--shape``: time and peak RSS of reading them.

Meshes (binary STL, what CAD exports): icospheres of 20 480, 327 680 and 1 310 720
triangles (every vertex on the convex hull: the worst case of the bounding ellipsoid), and a
CAD-like part, a composite of boxes and fine cylinders from ``trimesh.creation`` merged
into one mesh (63 511 vertices, two of its bodies touching).

Each case runs in a fresh process (python, numpy and trimesh imports included) under an
address-space limit of ``--limit-gb`` (so that a quadratic allocation fails there rather
than on the machine): ``prior`` = ``build_prior(prior_file=...)`` (open-edge check and
uniform-density pseudo-inertia), ``shape`` = ``build_prior(shape_file=...)`` (the minimum-
volume ellipsoid and the box), ``cli`` = ``fayet_identify bags/payload_noisy --json
--shape F --prior F``. Wall time, CPU time (user + system: on a loaded machine the wall
time is a multiple of it) and peak RSS of that process. Target: <= 10 s and <= 600 MB for
every mesh of up to 1 M faces.

Prints figures; asserts nothing. ``python bench/bench_meshes.py [--limit-gb G] [--skip-cli]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BAG = REPO / 'bags' / 'payload_noisy'

# the measured process: the address-space limit set, then the command in its place
LIMITED = 'import os, resource, sys; n = int(sys.argv[1]); '
LIMITED += 'resource.setrlimit(resource.RLIMIT_AS, (n, n)); os.execv(sys.argv[2], sys.argv[2:])'
READ = """
import sys
from fayet_ros.pipeline.prior_files import build_prior
what, path = sys.argv[1], sys.argv[2]
try:
    build_prior(**{what + '_file': path})
    print('ok')
except BaseException as err:
    print(f'{type(err).__name__}: {" ".join(str(err).split())[:70]}')
"""
WRITE = """
import sys
sys.path.insert(0, sys.argv[2])
import trimesh
from bench_meshes import cad_like
mesh = cad_like() if sys.argv[3] == 'cad' else trimesh.creation.icosphere(int(sys.argv[3]))
mesh.export(sys.argv[1])
print(len(mesh.vertices), len(mesh.faces))
"""


def cad_like() -> object:
    """Boxes and cylinders of a tool as a CAD export tessellates them, merged into one mesh."""
    import numpy as np
    import trimesh

    move = trimesh.transformations.translation_matrix
    parts = [
        # the handle: a fine cylinder; a grip of thin rings
        trimesh.creation.cylinder(radius=0.015, height=0.30, sections=4096),
        *(
            trimesh.creation.cylinder(
                radius=0.017, height=0.004, sections=2048, transform=move([0, 0, z])
            )
            for z in np.linspace(-0.12, 0.12, 10)
        ),
        # the head: a box, finely subdivided as CAD exporters do on fillets
        trimesh.creation.box(extents=(0.12, 0.04, 0.04), transform=move([0, 0, 0.17]))
        .subdivide_to_size(0.002),
        # a wedge on the head, touching it
        trimesh.creation.box(extents=(0.04, 0.04, 0.04), transform=move([0.08, 0, 0.17])),
    ]  # fmt: skip
    mesh = trimesh.util.concatenate(parts)
    mesh.merge_vertices()
    return mesh


def measured(cmd: list[str], limit: int) -> tuple[float, float, float, str]:
    """Wall and CPU seconds, peak RSS [MB] and the last line of stdout (or the exit status)."""
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, '-c', LIMITED, str(limit), *cmd],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=env,
        text=True,
    )
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    cpu = usage.ru_utime + usage.ru_stime
    lines = out.strip().splitlines()
    outcome = (
        f'exit {proc.returncode}' if cmd[0].endswith('fayet_identify') or not lines else lines[-1]
    )
    return wall, cpu, usage.ru_maxrss / 1024, outcome


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--limit-gb', type=float, default=4.0)
    parser.add_argument('--skip-cli', action='store_true')
    args = parser.parse_args()
    limit = int(args.limit_gb * 2**30)
    print(f'# meshes read as --prior / --shape (address space limited to {args.limit_gb:g} GB)')
    print(
        f'{"mesh":>20} {"vertices":>9} {"faces":>9}  {"case":>5} {"wall s":>7} {"CPU s":>6} '
        f'{"MB":>6}  outcome'
    )
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ('5', '7', '8', 'cad'):
            path = Path(tmp) / f'mesh_{kind}.stl'
            written = subprocess.run(
                [sys.executable, '-c', WRITE, str(path), str(REPO / 'bench'), kind],
                capture_output=True,
                text=True,
                check=True,
                env={**os.environ, 'PYTHONPATH': str(REPO)},
            )
            vertices, faces = (int(v) for v in written.stdout.split())
            name = 'CAD-like composite' if kind == 'cad' else f'icosphere {faces}'
            cases = ['prior', 'shape'] + ([] if args.skip_cli else ['cli'])
            for what in cases:
                if what == 'cli':
                    cmd = [str(BIN / 'fayet_identify'), str(BAG), '--json']
                    cmd += ['--shape', str(path), '--prior', str(path)]
                else:
                    cmd = [sys.executable, '-c', READ, what, str(path)]
                wall, cpu, rss, outcome = measured(cmd, limit)
                print(
                    f'{name:>20} {vertices:9d} {faces:9d}  {what:>5} {wall:7.2f} {cpu:6.2f} '
                    f'{rss:6.1f}  {outcome}',
                    flush=True,
                )
    print('target: <= 10 s and <= 600 MB for every mesh of up to 1 M faces')
    return 0


if __name__ == '__main__':
    sys.exit(main())
