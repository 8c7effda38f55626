r"""What a fleet identifies: the bags of the command line (a bag, or the bags found below a
folder) and of a manifest CSV (``bag,payload`` and per-bag options), as :class:`BagJob`\ s
with the pipeline options of the command line."""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
import os
from pathlib import Path

from fayet_ros.cli.fleet_task import BagJob
from fayet_ros.cli.options import CliError, UsageError, pipeline_settings, robot_input
from fayet_ros.errors import one_line
from fayet_ros.pipeline.config import PipelineSettings

__all__ = ['find_bags', 'read_manifest', 'jobs_of']


#: The manifest's columns: required, then optional (per-bag pipeline options).
MANIFEST_REQUIRED = ('bag', 'payload')
MANIFEST_OPTIONAL = ('pose_topic', 'wrench_topic', 'wrench_frame')


def _is_bag(path: Path) -> bool:
    if path.is_dir():
        # a rosbag2 folder; a folder of storage files without metadata is a (damaged) bag too
        return (path / 'metadata.yaml').is_file() or any(
            p.suffix in ('.mcap', '.db3') for p in path.iterdir() if p.is_file()
        )
    return path.suffix in ('.mcap', '.db3')


def find_bags(path: str) -> list[str]:
    """The bags at ``path``: the bag itself (a rosbag2 folder, a bare .mcap or .db3 file),
    or those found below a folder (sorted, recursively; a bag's own folder is not searched).
    Raises CliError when there is no such path or no bag below it."""
    root = Path(path)
    if not root.exists():
        raise CliError(f'no such bag or folder: {path!r}')
    if _is_bag(root):
        return [path]
    if not root.is_dir():
        raise CliError(f'{path!r} is not a bag (a rosbag2 folder, .mcap or .db3) nor a folder')
    found: list[str] = []

    def walk(folder: Path) -> None:
        for child in sorted(folder.iterdir()):
            if _is_bag(child):
                found.append(str(child))
            elif child.is_dir():
                walk(child)

    walk(root)
    if not found:
        raise CliError(f'no bags in {path!r} (rosbag2 folders, .mcap or .db3 files)')
    return found


@dataclass(frozen=True)
class ManifestRow:
    """One row of a manifest: the bag (relative paths from the manifest's folder), its
    payload and the optional per-bag options ('' = the command line's)."""

    bag: str
    payload: str
    line: int
    pose_topic: str = ''
    wrench_topic: str = ''
    wrench_frame: str = ''


def read_manifest(path: str) -> list[ManifestRow]:
    """The rows of a manifest CSV with the columns ``bag,payload`` and optionally
    ``pose_topic``, ``wrench_topic``, ``wrench_frame`` (body|world). Raises CliError (with
    the line) for a missing file, a wrong header, an empty bag or payload, a bad frame."""
    try:
        with open(path, newline='', encoding='utf-8-sig') as f:
            reader = csv.DictReader(f)
            header = [h.strip() for h in reader.fieldnames or []]
            missing = [c for c in MANIFEST_REQUIRED if c not in header]
            unknown = [c for c in header if c not in MANIFEST_REQUIRED + MANIFEST_OPTIONAL]
            if missing or unknown:
                raise CliError(
                    f'manifest {path}: expected the columns bag,payload (and optionally '
                    f'{",".join(MANIFEST_OPTIONAL)}), got {",".join(header) or "no header"}'
                )
            reader.fieldnames = header
            records = [(reader.line_num, rec) for rec in reader]
    except OSError as err:
        raise CliError(f'cannot read manifest {path}: {err.strerror or err}') from None
    except (csv.Error, UnicodeDecodeError) as err:
        raise CliError(f'manifest {path} is not a readable CSV: {one_line(err)}') from None
    folder = Path(path).resolve().parent
    rows = []
    for line, rec in records:
        values = {k: (v or '').strip() for k, v in rec.items() if k is not None}
        if None in rec:
            raise CliError(f'manifest {path}, line {line}: more fields than columns')
        if not any(values.values()):
            continue  # a blank line
        for column in MANIFEST_REQUIRED:
            if not values.get(column):
                raise CliError(f'manifest {path}, line {line}: empty {column}')
        frame = values.get('wrench_frame', '')
        if frame not in ('', 'body', 'world'):
            raise CliError(
                f'manifest {path}, line {line}: wrench_frame must be body or world, got {frame!r}'
            )
        bag_path = Path(values['bag'])
        rows.append(
            ManifestRow(
                str(bag_path if bag_path.is_absolute() else folder / bag_path),
                values['payload'],
                line,
                values.get('pose_topic', ''),
                values.get('wrench_topic', ''),
                frame,
            )
        )
    if not rows:
        raise CliError(f'manifest {path} lists no bags')
    return rows


def jobs_of(args: argparse.Namespace) -> list[BagJob]:
    """The bags of the command line (each its own payload), then the manifest's rows."""
    settings: dict[str, PipelineSettings] = {}

    def settings_for(frame: str, where: str) -> PipelineSettings:
        # the options of fayet_identify, with the manifest's wrench frame for this bag
        chosen = frame or args.wrench_frame
        if chosen not in settings:
            try:
                settings[chosen] = pipeline_settings(
                    argparse.Namespace(**{**vars(args), 'wrench_frame': chosen})
                )
            except UsageError as err:
                if not frame:
                    raise
                # the manifest's frame against the options: the manifest's content is wrong
                raise CliError(f'{where}: wrench_frame {frame}: {err}') from None
        return settings[chosen]

    jobs: list[BagJob] = []
    seen: dict[str, str] = {}
    robot = robot_input(args)

    def add(path: str, payload: str, where: str, row: ManifestRow | None = None) -> None:
        real = os.path.realpath(path)
        if real in seen:
            raise CliError(f'bag {path} is listed twice ({seen[real]} and {where})')
        seen[real] = where
        if robot is not None and row is not None and row.pose_topic:
            raise CliError(f'{where}: a pose_topic, and --joint-states or --tf: choose one')
        jobs.append(
            BagJob(
                len(jobs),
                path,
                payload,
                settings_for(row.wrench_frame if row else '', where),
                (row.pose_topic if row else '') or args.pose_topic,
                (row.wrench_topic if row else '') or args.wrench_topic,
                robot,
            )
        )

    for given in args.bags:
        for path in find_bags(given):
            add(path, path, f'argument {given}')
    if args.manifest:
        for row in read_manifest(args.manifest):
            add(row.bag, row.payload, f'{args.manifest} line {row.line}', row)
    return jobs
