"""Helpers shared by the tests: recordings, preprocessing, estimating, the console scripts.

(Fixtures and the environment of the test run are in conftest.py.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import shutil
import struct
import subprocess
import sys

import numpy as np

from fayet_ros import bag, sim
from fayet_ros.cli.identify import identify_parser
from fayet_ros.cli.options import pipeline_settings, robot_input
from fayet_ros.core.estimator import Estimator, EstimatorSettings
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.sums import FayetSums
from fayet_ros.pipeline.identification import Identification
from fayet_ros.pipeline.offline import identify_bag
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings, Samples
from fayet_ros.report import as_json

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
GRAVITY = np.array([0.0, 0.0, -9.81])
NOISY = sim.NOISY
NS = 1_000_000_000

payload_body = sim.payload_body
#: The node's estimator on a body-frame wrench (bias 'auto': estimated)
NODE_ESTIMATOR = EstimatorSettings(bias=True)


def payload_recording(
    *,
    seed: int = 1,
    duration: float = 30.0,
    noise: sim.Noise = sim.Noise(),
    wrench_frame: str = 'body',
) -> sim.Recording:
    """The payload under the robot excitation (the bundled payload bags' scenario)."""
    return sim.payload_experiment(
        duration=duration,
        gravity=GRAVITY,
        wrench_frame=wrench_frame,
        noise=noise,
        rng=np.random.default_rng(seed),
    )


def recording_of(
    motion: sim.SumOfSines,
    *,
    duration: float,
    seed: int,
    body: InertialParameters | None = None,
    noise: sim.Noise = NOISY,
    wrench_offset: float = 0.0,
) -> sim.Recording:
    """The payload (or ``body``) under ``motion``: pose 200 Hz, wrench 1 kHz, noise drawn
    with ``seed``."""
    return sim.record(
        sim.payload_body() if body is None else body,
        motion.sample,
        duration=duration,
        pose_rate=200.0,
        wrench_rate=1000.0,
        gravity=GRAVITY,
        wrench_offset=wrench_offset,
        noise=noise,
        rng=np.random.default_rng(seed),
    )


def preprocess(rec: sim.Recording, settings: PreprocessSettings = PreprocessSettings()) -> Samples:
    """A recording through the preprocessor in one piece (push all, finish)."""
    pre = Preprocessor(settings)
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    return pre.finish()


def sums_of(samples: Samples, sl: slice = slice(None)) -> FayetSums:
    sums = FayetSums()
    sums.add(samples.Psi[sl], samples.Gamma[sl], samples.weights[sl])
    return sums


def estimate(samples: Samples, **settings: object) -> Estimator:
    """An estimator with these samples, solved once (settings: EstimatorSettings fields)."""
    est = Estimator(EstimatorSettings(**settings))  # type: ignore[arg-type]
    est.update(samples.Psi, samples.Gamma, samples.weights)
    est.solve()
    return est


def errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """``mass`` [relative], ``com`` [m], ``inertia`` [Frobenius relative] errors
    (:func:`fayet_ros.report.as_json.errors` under short names)."""
    e = as_json.errors(est, truth)
    return {'mass': e['mass_rel'], 'com': e['com_m'], 'inertia': e['inertia_rel']}


@dataclass(frozen=True)
class BagRecording:
    """A bag's pose and wrench arrays and its ground truth."""

    pose: bag.PoseArrays
    wrench: bag.WrenchArrays
    truth: InertialParameters

    @property
    def t0(self) -> int:
        return int(min(self.pose.stamps[0], self.wrench.stamps[0]))

    @property
    def duration(self) -> float:
        return (int(max(self.pose.stamps[-1], self.wrench.stamps[-1])) - self.t0) / NS

    @classmethod
    def of(cls, rec: sim.Recording) -> BagRecording:
        return cls(
            bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
            bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, 'body'),
            rec.truth,
        )


def load_bag(path: Path) -> BagRecording:
    """Every pose and wrench message of a bag (topics /pose, /wrench) and its truth."""
    chunks = list(bag.iter_chunks(path, pose_topic='/pose', wrench_topic='/wrench'))
    pose = bag.PoseArrays(
        *(
            np.concatenate([getattr(c.pose, f) for c in chunks])
            for f in ('stamps', 'positions', 'quaternions')
        ),
        chunks[0].pose.frame_id,
    )
    wrench = bag.WrenchArrays(
        *(
            np.concatenate([getattr(c.wrench, f) for c in chunks])
            for f in ('stamps', 'forces', 'torques')
        ),
        chunks[0].wrench.frame_id,
    )
    record = bag.read_inertia(path)
    assert record is not None, f'{path} has no ground truth'
    return BagRecording(pose, wrench, InertialParameters(record.mass, record.com, record.inertia))


_ENTRIES = {
    'fayet_identify': 'fayet_ros.cli.identify:identify_main',
    'fayet_simulate': 'fayet_ros.cli.simulate:simulate_main',
    'fayet_play': 'fayet_ros.ros.play:main',
    'fayet_node': 'fayet_ros.ros.node:main',
    'fayet_excite': 'fayet_ros.cli.excite:main',
}


def script(name: str) -> str | None:
    """The installed console script ``name`` of this environment (None if not installed)."""
    return shutil.which(name, path=str(Path(sys.executable).parent))


def identify_as_cli(path: str | Path, *options: str) -> Identification:
    """``fayet_identify PATH OPTIONS`` in process: the command line's settings (defaults
    included, e.g. ``--time-offset auto``) and pose source, through :func:`identify_bag`."""
    args = identify_parser().parse_args([str(path), *options])
    return identify_bag(str(path), pipeline_settings(args), robot=robot_input(args))


def run_cli(name: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run a console script as a user would (the installed entry point when there is one)."""
    script_path = script(name)
    if script_path:
        cmd = [script_path, *args]
    else:
        module, func = _ENTRIES[name].split(':')
        code = f'import sys; from {module} import {func}; sys.exit({func}(sys.argv[1:]))'
        cmd = [sys.executable, '-c', code, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO)


#: An un-zeroed sensor
BIAS = sim.Sensor(bias_force=(2.0, -1.5, 3.0), bias_torque=(0.1, -0.05, 0.08))


def static_poses(seed: int) -> sim.Recording:
    """The body at rest at 12 orientations, 3 s each, the robot turning it slowly between them
    (3 s moves), pose 200 Hz, wrench 1 kHz, noise, the sensor's offset."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(11, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turns = axes * rng.uniform(0.6, 1.2, size=(11, 1))
    motion = sim.StopAndGo(
        np.zeros((11, 3)), turns, move_time=3.0, ramp_time=1.0, rest_time=3.0, initial_rest=3.0
    )
    rec = sim.record(
        payload_body(), motion.sample, duration=motion.duration, pose_rate=200.0,
        wrench_rate=1000.0, gravity=GRAVITY, noise=NOISY, rng=rng,
    )  # fmt: skip
    return sim.measured(rec, BIAS)


def message_spans(path: Path) -> list[tuple[int, int]]:
    """File offsets [start, end) of every pose and wrench Message record of an intact MCAP
    file with uncompressed chunks (read with the mcap library, records walked here)."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    spans = []
    channels: dict[int, str] = {}
    with open(path, 'rb') as f:
        reader = StreamReader(f, emit_chunks=True)
        records = iter(reader.records)
        pos = 8
        for rec in records:
            if isinstance(rec, Chunk):
                assert rec.compression == ''
                base = pos + 9 + 40  # the records of an uncompressed chunk, in the file
                o = 0
                while o < len(rec.data):
                    op, length = rec.data[o], struct.unpack_from('<Q', rec.data, o + 1)[0]
                    if op == 0x04:
                        cid = struct.unpack_from('<H', rec.data, o + 9)[0]
                        (tlen,) = struct.unpack_from('<I', rec.data, o + 13)
                        channels[cid] = rec.data[o + 17 : o + 17 + tlen].decode()
                    if op == 0x05:
                        cid = struct.unpack_from('<H', rec.data, o + 9)[0]
                        if channels[cid] in ('/pose', '/wrench'):
                            spans.append((base + o, base + o + 9 + length))
                    o += 9 + length
            pos = f.tell()
    return spans
