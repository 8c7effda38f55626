"""`make bench`, fleet part: fayet_fleet on 200 noisy recordings of 20 payloads plus two damaged.

The fleet (:func:`make_fleet`, also used by test/test_fleet.py): 20 payloads, each a variant of
the simulator's 2 kg tool (scaled, turned, shifted, with a box added: 1.6 - 4.6 kg with seed
20), each recorded 10 times for 10 s with the noise of the bundled noisy bags (seeded),
written by the simulator's own writer (what ``fayet_simulate`` writes), listed in a manifest
``bag,payload``;
plus two damaged recordings of payloads 3 and 7 (storage file overwritten with random bytes,
storage file cut after 64 bytes).

Figures printed:

- rows: ok and error rows, the two reasons
- accuracy: per payload, the merged error against the median error of its ten single
  recordings (mass relative, COM [m], inertia Frobenius relative); over all payloads, the
  root-mean-square errors, each parameter (m, c, I_G entries) normalised by its spread over
  the 200 single recordings
- exactness: each payload's estimate against the same bags' sums merged serially in this
  process (max relative difference of H), and 1 worker against 2 workers (bit for bit)
- throughput: bags/s and messages/s for 1 and 2 local workers (the processing phase, and the
  whole command), with the machine's load average before each run
- a separately started ``dask scheduler`` and two ``dask worker`` processes (127.0.0.1,
  free ports): the same result; then one worker killed (SIGKILL) mid-run: the same result
- memory: the client's peak RSS (its own, not its workers') with 50 and with 200 bags
- start-up: import times of fayet_ros.cli.identify (fayet_identify) and fayet_ros.cli.fleet

Prints figures; asserts nothing (the targets are stated beside them).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
BIN = Path(sys.executable).parent

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from fayet_ros import sim  # noqa: E402
from fayet_ros.core.inertia import InertialParameters, box, composite  # noqa: E402
from fayet_ros.pipeline.recordings import write_recording  # noqa: E402
from fayet_ros.report import as_json  # noqa: E402

GRAVITY = (0.0, 0.0, -9.81)
#: Payloads whose recording is damaged (one each), and how.
DAMAGED = {3: 'random', 7: 'truncated'}


# ---------------------------------------------------------------------- the fleet
def _rotation(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rotvec).as_matrix()


def payload_bodies(n: int, rng: np.random.Generator) -> list[InertialParameters]:
    """n different payloads: the simulator's tool scaled by 0.5 - 2, turned and shifted
    (up to about 1 cm), with a box of 0.2 - 1.2 kg added off its axis."""
    base = sim.payload_body()
    bodies = []
    for _ in range(n):
        f = 0.5 + 1.5 * rng.random()
        turned = base.transformed(_rotation(rng.normal(0, 0.4, 3)),
                                  rng.normal(0, 0.01, 3))  # fmt: skip
        scaled = InertialParameters(f * turned.mass, turned.com, f * turned.inertia)
        extra = box(
            0.2 + rng.random(),
            rng.uniform(0.02, 0.08, 3),
            center=rng.normal(0, 0.03, 3) + [0.0, 0.0, 0.05],
            rotation=_rotation(rng.normal(0, 1, 3)),
        )
        bodies.append(composite(scaled, extra))
    return bodies


def _damage(path: Path, how: str, rng: np.random.Generator) -> None:
    storage = next(path.glob('*.mcap'))
    data = storage.read_bytes()
    if how == 'random':
        storage.write_bytes(rng.integers(0, 256, len(data), dtype=np.uint8).tobytes())
    else:
        storage.write_bytes(data[:64])


def make_fleet(
    folder: Path,
    *,
    payloads: int = 20,
    recordings: int = 10,
    duration: float = 10.0,
    damaged: bool = True,
    seed: int = 20,
) -> tuple[Path, dict[str, InertialParameters]]:
    """Write the fleet under ``folder`` (``pNN/rMM`` bags) and its manifest; returns the
    manifest's path and the true parameters of each payload. Rows: payload by payload, the
    damaged recordings last."""
    rng = np.random.default_rng(seed)
    bodies = payload_bodies(payloads, rng)
    rows, truth = [], {}
    for j, body in enumerate(bodies):
        name = f'p{j:02d}'
        truth[name] = body
        for r in range(recordings):
            path = folder / name / f'r{r:02d}'
            rec = sim.payload_experiment(
                duration=duration,
                gravity=GRAVITY,
                noise=sim.NOISY,
                rng=np.random.default_rng([seed, j, r]),
                body=body,
            )
            write_recording(rec, str(path))
            rows.append((f'{name}/r{r:02d}', name))
    if damaged:
        for j, how in DAMAGED.items():
            if j >= payloads:
                continue
            name = f'p{j:02d}'
            path = folder / name / f'damaged_{how}'
            rec = sim.payload_experiment(
                duration=duration,
                gravity=GRAVITY,
                noise=sim.NOISY,
                rng=np.random.default_rng([seed, j, 99]),
                body=bodies[j],
            )
            write_recording(rec, str(path))
            _damage(path, how, rng)
            rows.append((f'{name}/damaged_{how}', name))
    manifest = folder / 'manifest.csv'
    with open(manifest, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(['bag', 'payload'])
        writer.writerows(rows)
    return manifest, truth


# ---------------------------------------------------------------------- figures
def accuracy(result: dict[str, Any], truth: dict[str, InertialParameters]) -> dict[str, Any]:
    """Per payload: merged and single-recording errors; overall: normalised RMS ratio."""
    per_payload = {}
    singles: dict[str, list[np.ndarray]] = {}
    merged: dict[str, np.ndarray] = {}
    for row in result['bags']:
        if row['status'] == 'ok':
            p = InertialParameters(row['mass'], row['com'], row['inertia'])
            t = truth[row['payload']]
            singles.setdefault(row['payload'], []).append(_params(p) - _params(t))
            per_payload.setdefault(row['payload'], {'single': []})['single'].append(
                as_json.errors(p, t)
            )
    for row in result['payloads']:
        p = InertialParameters(row['mass'], row['com'], row['inertia'])
        t = truth[row['payload']]
        merged[row['payload']] = _params(p) - _params(t)
        per_payload[row['payload']]['merged'] = as_json.errors(p, t)
    # each of the 10 parameters normalised by its RMS error over all single recordings
    all_single = np.concatenate([np.array(v) for v in singles.values()])
    scale = np.sqrt(np.mean(all_single**2, axis=0))
    rms_single = float(np.sqrt(np.mean((all_single / scale) ** 2)))
    rms_merged = float(np.sqrt(np.mean((np.array(list(merged.values())) / scale) ** 2)))
    return {'per_payload': per_payload, 'rms_ratio': rms_single / rms_merged}


def _params(p: InertialParameters) -> np.ndarray:
    # m, c, and the six independent entries of I_G
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


def serial_merge(manifest: Path) -> dict[str, np.ndarray]:
    """Each payload's H from its bags' sums computed and merged in this process, in the
    manifest's order, with fayet_fleet's settings (the reference of the fleet's exactness)."""
    from fayet_ros.cli.fleet import fleet_parser
    from fayet_ros.cli.fleet_input import jobs_of
    from fayet_ros.core.estimator import Estimator
    from fayet_ros.pipeline.offline import bag_sums

    acc: dict[str, Estimator] = {}
    for job in jobs_of(fleet_parser().parse_args(['--manifest', str(manifest)])):
        try:
            state = bag_sums(job.path, job.settings)
        except Exception:  # noqa: BLE001 - the damaged ones
            continue
        est = Estimator(job.settings.estimator)
        est.load_arrays(state)
        acc.setdefault(job.payload, Estimator(job.settings.estimator)).merge(est)
    out = {}
    for name, est in acc.items():
        est.solve()
        assert est.H is not None
        out[name] = est.H
    return out


def max_rel_diff(result: dict[str, Any], reference: dict[str, np.ndarray]) -> float:
    worst = 0.0
    for row in result['payloads']:
        H, R = np.array(row['pseudo_inertia']), reference[row['payload']]
        worst = max(worst, float(np.abs(H - R).max() / np.abs(R).max()))
    return worst


SPIN = (
    'import time\n'
    't = time.perf_counter()\n'
    'x = 0\n'
    'for i in range(2 * 10**7): x += i\n'
    'print(time.perf_counter() - t)\n'
)


def machine_parallelism() -> float:
    """What two cores give now: two CPU-bound processes at once against one alone (the
    throughput ratio, 2.0 on two idle cores), the ceiling of any 2-worker speed-up."""
    alone = float(subprocess.run([sys.executable, '-c', SPIN], capture_output=True,
                                 text=True, check=True).stdout)  # fmt: skip
    procs = [subprocess.Popen([sys.executable, '-c', SPIN], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]  # fmt: skip
    both = [float(p.communicate()[0]) for p in procs]
    return 2 * alone / max(both)


def load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


FLEET = [str(BIN / 'fayet_fleet')]
# the client's own peak RSS, not its workers': VmHWM of its memory map (ru_maxrss would keep
# the high-water mark of the bench process it was forked from, across exec)
PEAK = (
    'import sys\n'
    'from fayet_ros.cli.fleet import main\n'
    'code = main(sys.argv[1:])\n'
    'hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]\n'
    'print("peak_rss_kb", hwm, file=sys.stderr)\n'
    'sys.exit(code)\n'
)


def run_fleet(*args: str) -> tuple[float, dict[str, Any], int]:
    """fayet_fleet with --out JSON: wall time, the JSON, the client's peak RSS [kB]."""
    out = Path(tempfile.mkdtemp()) / 'fleet.json'
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, '-c', PEAK, *args, '--out', str(out)],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f'error: fayet_fleet {" ".join(args)} failed: {proc.stderr[-2000:]}')
    peak = int(proc.stderr.split('peak_rss_kb')[1].split()[0])
    doc = json.loads(out.read_text())
    shutil.rmtree(out.parent)
    return wall, doc, peak


def processing(jobs_args: list[str], workers: int) -> tuple[float, int, int, float]:
    """The processing phase alone (identify_fleet on a ready local cluster): seconds, bags,
    messages, and the median wall time of a task on its worker [s] (it grows when the
    workers and the client share too few cores)."""
    from distributed import get_task_stream

    from fayet_ros.cli.fleet import fleet_parser
    from fayet_ros.cli.fleet_client import local_client
    from fayet_ros.cli.fleet_input import jobs_of
    from fayet_ros.cli.fleet_merge import identify_fleet

    args = fleet_parser().parse_args(jobs_args)
    jobs = jobs_of(args)
    with local_client(workers) as client:
        client.run(lambda: None)  # workers up and connected
        with get_task_stream(client) as stream:
            res = identify_fleet(jobs, client)
    task = statistics.median(
        s['stop'] - s['start']
        for t in stream.data
        for s in t['startstops']
        if s['action'] == 'compute'
    )
    return res.seconds, len(res.bags), res.messages, task


class ExternalCluster:
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (free ports, found
    through a scheduler file), each in a session of its own; stopped in ``close``."""

    def __init__(self, workers: int, folder: Path) -> None:
        self.procs: list[subprocess.Popen] = []
        sched_file = folder / 'scheduler.json'
        common = ['--dashboard-address', '127.0.0.1:0', '--no-dashboard']
        try:
            self._start(['scheduler', '--host', '127.0.0.1', '--port', '0',
                         '--scheduler-file', str(sched_file), *common])  # fmt: skip
            deadline = time.monotonic() + 60
            while not sched_file.exists():
                if time.monotonic() > deadline:
                    raise RuntimeError('dask scheduler did not start')
                time.sleep(0.1)
            time.sleep(0.2)  # written whole
            self.address = json.loads(sched_file.read_text())['address']
            for _ in range(workers):
                self._start(['worker', '--scheduler-file', str(sched_file), '--nthreads', '1',
                             '--nworkers', '1', '--host', '127.0.0.1', *common])  # fmt: skip
        except BaseException:
            self.close()
            raise

    def _start(self, args: list[str]) -> None:
        self.procs.append(
            subprocess.Popen(
                [str(BIN / 'dask'), *args],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def kill_one_worker_mid_run(address: str, run: subprocess.Popen) -> tuple[int, int]:
    """Once a worker is running a fleet task (and the run goes on), SIGKILL that worker's
    process; returns (its pid, tasks it held)."""
    from distributed import Client

    with Client(address, set_as_default=False, timeout=10) as observer:
        pids = observer.run(os.getpid)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and run.poll() is None:
            busy = {
                w: [k for k in keys if 'fayet-bag' in str(k)]
                for w, keys in observer.processing().items()
            }
            victims = [w for w, keys in busy.items() if keys and w in pids]
            if victims:
                os.kill(pids[victims[0]], signal.SIGKILL)
                return pids[victims[0]], len(busy[victims[0]])
            time.sleep(0.01)
    raise RuntimeError('no worker was running a fleet task')


def main() -> int:
    work = Path(tempfile.mkdtemp(prefix='fayet_fleet_bench_'))
    try:
        return _bench(work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _bench(work: Path) -> int:
    print(f'# fayet_fleet: 20 payloads x 10 recordings of 10 s (noisy) + 2 damaged; '
          f'load average {load()} ({os.cpu_count()} cores)', flush=True)  # fmt: skip
    t0 = time.perf_counter()
    manifest, truth = make_fleet(work / 'fleet')
    print(f'written in {time.perf_counter() - t0:.1f} s', flush=True)
    margs = ['--manifest', str(manifest)]

    # --- throughput: 1 and 2 local workers, processing phase and whole command
    rows = []
    for workers in (1, 2) * 3:  # interleaved, so both see the same machine load
        if workers == 1:
            print(f'two CPU-bound processes at once against one: {machine_parallelism():.2f}x '
                  '(what the machine gives two workers now)', flush=True)  # fmt: skip
        before = load()
        sec, bags, msgs, task = processing(margs, workers)
        rows.append((workers, sec, bags, msgs, before))
        print(f'{workers} worker(s): {sec:6.2f} s  {bags / sec:6.2f} bags/s  '
              f'{msgs / sec:10,.0f} messages/s  task {1e3 * task:5.1f} ms (median)  '
              f'(load before: {before})', flush=True)  # fmt: skip
    best = {w: min(r[1] for r in rows if r[0] == w) for w in (1, 2)}
    med = {w: statistics.median(r[1] for r in rows if r[0] == w) for w in (1, 2)}
    print(f'speed-up 2 vs 1 workers, median of 3 each: {med[1] / med[2]:.2f}x', flush=True)
    print(
        f'speed-up 2 vs 1 workers, best of 3 each: {best[1] / best[2]:.2f}x (target >= 1.7x)',
        flush=True,
    )
    walls = {}
    docs = {}
    peaks = {}
    for workers in (1, 2):
        wall, docs[workers], peaks[workers] = run_fleet(*margs, '--jobs', str(workers))
        walls[workers] = wall
        n = len(docs[workers]['bags'])
        print(
            f'whole command, {workers} worker(s): {wall:6.2f} s ({n / wall:.2f} bags/s, '
            'cluster start included)',
            flush=True,
        )
    doc = docs[2]

    # --- rows
    ok = [r for r in doc['bags'] if r['status'] == 'ok']
    bad = [r for r in doc['bags'] if r['status'] == 'error']
    print(f'\n# rows: {len(ok)} ok, {len(bad)} error (target 200 ok, 2 error)')
    for r in bad:
        print(f'  {Path(r["bag"]).relative_to(manifest.parent)}: {r["error"]}')

    # --- accuracy
    acc = accuracy(doc, truth)
    print('\n# accuracy: merged (10 x 10 s) against the median of the 10 single recordings')
    print(f'{"payload":8s} {"mass rel single/merged":>26s} {"ratio":>6s} '
          f'{"COM mm single/merged":>24s} {"ratio":>6s} {"inertia % single/merged":>26s} '
          f'{"ratio":>6s}')  # fmt: skip
    counts = dict.fromkeys(('mass_rel', 'com_m', 'inertia_rel'), 0)
    ratios: dict[str, list[float]] = {k: [] for k in counts}
    for name, e in acc['per_payload'].items():
        cells = []
        for key, scale in (('mass_rel', 1.0), ('com_m', 1e3), ('inertia_rel', 100.0)):
            single = statistics.median(s[key] for s in e['single'])
            merged = e['merged'][key]
            ratio = single / merged
            ratios[key].append(ratio)
            counts[key] += ratio >= 2.5
            cells.append(f'{scale * single:12.3e} {scale * merged:12.3e} {ratio:6.2f}')
        print(f'{name:8s} ' + ' '.join(cells) + f'  ({len(e["single"])} single)')
    for key in counts:
        print(f'{key:12s}: payloads with ratio >= 2.5: {counts[key]} of 20; median ratio '
              f'{statistics.median(ratios[key]):.2f}')  # fmt: skip
    print(f'RMS error of the 10 parameters (each normalised by its spread over the 200 '
          f'single recordings), single / merged: {acc["rms_ratio"]:.2f} '
          '(ideal sqrt(10) = 3.16, target >= 2.5)')  # fmt: skip

    # --- exactness
    reference = serial_merge(manifest)
    print(f'\n# exactness: fleet (2 workers) vs serial merge in one process: max relative '
          f'difference of H {max_rel_diff(doc, reference):.1e} (target <= 1e-12)')  # fmt: skip
    print(f'1 worker vs 2 workers, bit for bit: {docs[1] == docs[2]}')

    # --- an external cluster, then a worker killed mid-run
    ext = ExternalCluster(2, work)
    try:
        wall, tcp_doc, _ = run_fleet(*margs, '--scheduler', ext.address)
        print(f'\n# dask scheduler + 2 dask worker processes ({ext.address}): {wall:.2f} s, '
              f'same result as the local cluster: {tcp_doc == doc}')  # fmt: skip
        out = work / 'killed.json'
        run = subprocess.Popen(
            [*FLEET, *margs, '--scheduler', ext.address, '--out', str(out)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        pid, held = kill_one_worker_mid_run(ext.address, run)
        _, err = run.communicate(timeout=600)
        killed = json.loads(out.read_text())
        print(f'worker pid {pid} killed (SIGKILL) holding {held} task(s); exit {run.returncode}, '
              f'same result: {killed == doc}')  # fmt: skip
    finally:
        ext.close()

    # --- memory: 50 vs 200 bags (first 5 payloads vs all 20)
    small = manifest.parent / 'manifest50.csv'  # the bags' paths are relative to it
    lines = manifest.read_text().splitlines()
    small.write_text('\n'.join(lines[:51]) + '\n')
    _, doc50, peak50 = run_fleet('--manifest', str(small), '--jobs', '2')
    print(f'\n# client peak RSS: {len(doc50["bags"])} bags {peak50 / 1024:.1f} MB, '
          f'{len(doc["bags"])} bags {peaks[2] / 1024:.1f} MB '
          f'(ratio {peaks[2] / peak50:.2f}; 1.0 = independent of the number of bags)')  # fmt: skip

    # --- start-up
    def import_time(module: str) -> float:
        times = []
        for _ in range(5):
            t = time.perf_counter()
            subprocess.run([sys.executable, '-c', f'import {module}'], check=True)
            times.append(time.perf_counter() - t)
        return statistics.median(times)

    cli = import_time('fayet_ros.cli.identify')
    print(f'\n# start-up: import fayet_ros.cli.identify {cli:.3f} s, '
          f'import fayet_ros.ros.node {import_time("fayet_ros.ros.node"):.3f} s, '
          f'import fayet_ros.cli.fleet + distributed '
          f'{import_time("fayet_ros.cli.fleet, distributed"):.3f} s (median of 5); '
          'test_architecture keeps dask, pyarrow and tqdm out of the others')  # fmt: skip
    return 0


if __name__ == '__main__':
    sys.exit(main())
