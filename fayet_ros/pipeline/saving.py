"""Where ``fayet_node``'s ``~/save`` writes, ROS-free: the output folder fixed at start-up,
save paths confined to it, and atomic writes.

- ``output_dir``: the one folder ``~/save`` writes into, fixed at start-up. '' = the folder
  of ``save_path`` when that is absolute, else of ``state_file``, else
  ``$ROS_HOME/fayet_ros`` (``$ROS_HOME`` unset: ``~/.ros``, where ROS 2 keeps its logs).
  Resolved once (symlinks too); created at the first save.
- ``save_path``: a prefix, the files are ``<prefix>.urdf``, ``.yaml`` and ``.json``;
  relative = in output_dir; '' = ``<output_dir>/<state_file's name without .npz>``, or
  without a state file ``<output_dir>/<node name>``. A prefix whose folder, symlinks
  resolved, is not output_dir or a folder below it is refused (:class:`SaveError`), when the
  parameter is set and again at each save (a symlink made since).
- Each file is written to a new temporary file in its own folder (mode 0644 less the umask,
  created exclusively, never through a symlink) and renamed over the old one: a reader sees
  the old file or the new one, and a symlink in the file's place is replaced, not followed.
"""

from __future__ import annotations

from collections.abc import Mapping
import contextlib
import errno
import os
import secrets

__all__ = [
    'SaveError',
    'ros_home',
    'resolve_output_dir',
    'confine',
    'save_prefix',
    'write_files',
]

_MODE = 0o644


class SaveError(ValueError):
    """A save path that is not in output_dir, or names no file."""


def ros_home(environ: Mapping[str, str] | None = None) -> str:
    """``$ROS_HOME``, or ``~/.ros`` when it is unset or empty."""
    env = os.environ if environ is None else environ
    return os.path.expanduser(env.get('ROS_HOME') or os.path.join('~', '.ros'))


def resolve_output_dir(
    output_dir: str,
    *,
    save_path: str = '',
    state_file: str = '',
    environ: Mapping[str, str] | None = None,
) -> str:
    """The absolute output folder (symlinks resolved) of the start-up parameters."""
    if output_dir:
        folder = output_dir
    elif save_path and os.path.isabs(save_path):
        folder = os.path.dirname(save_path)
    elif state_file:
        folder = os.path.dirname(os.path.abspath(state_file))
    else:
        folder = os.path.join(ros_home(environ), 'fayet_ros')
    try:
        return os.path.realpath(folder)
    except ValueError as err:  # a NUL byte
        raise SaveError(f'Expected output_dir to be a folder, got {folder!r}: {err}.') from None


def confine(prefix: str, output_dir: str) -> str:
    """The absolute ``prefix`` (relative: in ``output_dir``) with its folder's symlinks
    resolved; :class:`SaveError` when that folder is not ``output_dir`` or below it."""
    try:
        path = os.path.join(output_dir, prefix)
        folder = os.path.realpath(os.path.dirname(path))
    except (TypeError, ValueError) as err:
        raise SaveError(f'Expected save_path to be a path, got {prefix!r}: {err}.') from None
    name = os.path.basename(path)
    if name in ('', '.', '..') or '\0' in name:
        raise SaveError(f'Expected save_path to name files (a prefix), got {prefix!r}.')
    if os.path.commonpath([folder, output_dir]) != output_dir:
        raise SaveError(
            f'Expected save_path in output_dir {output_dir} (fixed at start-up), got '
            f'{prefix!r} (in {folder}).'
        )
    return os.path.join(folder, name)


def save_prefix(save_path: str, *, output_dir: str, state_file: str, node_name: str) -> str:
    """Where ``~/save`` writes (module docstring), confined to ``output_dir``."""
    if not save_path:
        stem = os.path.splitext(os.path.basename(state_file))[0] if state_file else ''
        save_path = stem or node_name
    return confine(save_path, output_dir)


def _write(dir_fd: int, name: str, text: str) -> None:
    tmp = f'.{name}.{secrets.token_hex(4)}.tmp'
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    fd = os.open(tmp, flags, _MODE, dir_fd=dir_fd)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=dir_fd)
        raise


def write_files(prefix: str, texts: Mapping[str, str], *, output_dir: str) -> list[str]:
    """Write ``<prefix><suffix>`` for each text, atomically (module docstring); the paths.
    :class:`SaveError` outside ``output_dir``, OSError when the folder cannot be written."""
    if os.path.lexists(output_dir) and not os.path.isdir(output_dir):
        raise NotADirectoryError(errno.ENOTDIR, 'output_dir is not a folder', output_dir)
    os.makedirs(output_dir, exist_ok=True)
    prefix = confine(prefix, output_dir)  # again: a symlink may have been made since
    folder, name = os.path.split(prefix)
    dir_fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        for suffix, text in texts.items():
            _write(dir_fd, name + suffix, text)
    finally:
        os.close(dir_fd)
    return [prefix + suffix for suffix in texts]
