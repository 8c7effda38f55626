"""The state file: the running sums saved so that a restarted node goes on where it stopped.

With ``state_file`` set, the sums are saved atomically
(:meth:`fayet_ros.core.estimator.Estimator.save`) every ``state_period`` seconds of data (0:
every window) and at each flush, together with the settings the sums depend on
(:func:`state_meta`); a file made with the same settings is resumed by
:meth:`StateFile.restore`; a corrupt or incompatible one is never trusted (moved aside to
``<state_file>.rejected``). A kill -9 loses at most ``state_period`` plus ``latency`` seconds
of data. A reset and a change of a setting that restarts the sums delete it.
"""

from __future__ import annotations

from collections.abc import Callable
import os
from typing import TYPE_CHECKING

import numpy as np

from fayet_ros.pipeline.estimate import MIN_SAMPLES, Estimate
from fayet_ros.preprocess.preprocessor import PreprocessSettings

if TYPE_CHECKING:
    from fayet_ros.core.estimator import Estimator
    from fayet_ros.pipeline.config import PipelineSettings

__all__ = ['StateFile', 'state_meta']


def state_meta(pre: PreprocessSettings) -> dict[str, str]:
    """The settings the running sums depend on, as strings pinned in the state file (a file
    made with other values is refused)."""
    return {
        'wrench_frame': pre.wrench_frame,
        'wrench_sign': f'{pre.wrench_sign:+g}',
        'gravity': ' '.join(repr(float(g)) for g in pre.gravity),
        'cutoff': repr(float(pre.cutoff)),
        'stencil': str(int(pre.stencil)),
    }


class StateFile:
    """The state file's part of :class:`~fayet_ros.pipeline.identifier.Identifier` (a mixin:
    it reads and sets the identifier's sums, sign and stamps)."""

    if TYPE_CHECKING:  # the Identifier's, that these methods use
        settings: PipelineSettings
        estimator: Estimator
        state_path: str
        state_note: str
        state_problem: str
        resumed: str
        unsaved: float
        saves: int
        _sample_ns: int | None
        _sign: float
        _sign_settled: bool
        _log: Callable[[str, str], None]

        def _solve(self, *, cold: bool = False) -> Estimate: ...
        def _process(
            self, *, flush: bool, solve: bool = True, cold: bool = False
        ) -> Estimate | None: ...
        @property
        def needs_flush(self) -> bool: ...

    def restore(self) -> Estimate | None:
        """Resume the sums from the state file if it is there and trusted (module
        docstring); otherwise start empty and say why. The resumed estimate, if there is
        enough data for one."""
        path = self.state_path
        if not path:
            return None
        if not os.path.exists(path):
            self.state_note = 'none at start: started empty'
            self._log(
                'info',
                f'no state file {path} yet: starting empty, saving every '
                f'{self.settings.save_every:g} s of data',
            )
            return None
        try:
            self.estimator.load(path, **state_meta(self.settings.preprocess))
        except Exception as err:  # noqa: BLE001 - whatever fails, the file is not trusted
            reason = str(err) if isinstance(err, ValueError) else f'{type(err).__name__}: {err}'
            aside = f'{path}.rejected'
            try:
                os.replace(path, aside)
                reason += f' (moved to {aside})'
            except OSError as move_error:
                reason += f' (could not move it aside: {move_error.strerror})'
            self.state_problem = self.state_note = f'ignored at start: {reason}'
            self._log('warning', f'state file not trusted, starting empty: {reason}')
            return None
        sums = self.estimator.sums
        self.resumed = f'{sums.count} samples ({sums.duration:.3f} s of data)'
        self.state_note = f'resumed {self.resumed}'
        self._sample_ns = saved_stamp(path)
        self._sign, self._sign_settled = saved_sign(path)
        self._log(
            'info', f'resumed {sums.count} samples / {sums.duration:.1f} s of data from {path}'
        )
        if sums.count >= MIN_SAMPLES and sums.duration >= self.settings.min_duration:
            return self._solve()
        return None

    def _save_state(self) -> None:
        sums = self.estimator.sums
        try:
            self.estimator.save(
                self.state_path,
                **state_meta(self.settings.preprocess),
                last_sample=str(self._sample_ns or 0),
                data_sign=f'{self._sign:+g} {int(self._sign_settled)}',
            )
        except (OSError, ValueError) as err:
            problem = f'not saved: {err}'
            if problem != self.state_problem:  # once per new problem, not every window
                self._log('warning', f'state file {self.state_path} {problem}')
            self.state_problem = self.state_note = problem
            return
        self.unsaved = 0.0
        self.saves += 1
        self.state_problem = ''
        self.state_note = f'saved {sums.count} samples ({sums.duration:.3f} s of data)'

    def _forget_state(self) -> None:
        """Delete the state file (a reset, or new settings: its sums no longer apply)."""
        self.unsaved = 0.0
        if not self.state_path:
            return
        try:
            os.unlink(self.state_path)
        except FileNotFoundError:
            pass
        except OSError as err:
            self.state_problem = self.state_note = f'not deleted: {err}'
            self._log('warning', f'state file {self.state_path} {self.state_problem}')
            return
        self.state_problem = ''
        self.state_note = 'deleted (sums restarted)'

    def save_on_exit(self) -> tuple[bool, str] | None:
        """A clean shutdown: the buffered input goes into the sums (the stream ends, as at a
        flush, without a solve) and the state file is saved. Returns (saved, a line for the
        log), or None when there was nothing to save."""
        if not self.state_path:
            return None
        saves = self.saves
        if self.needs_flush:
            self._process(flush=True, solve=False)  # saves the state file, as every flush
        if self.unsaved > 0:
            self._save_state()
        if self.saves == saves and not self.state_problem:
            return None  # nothing new since the last save
        if self.state_problem:
            return False, f'state file {self.state_path} {self.state_problem}'
        sums = self.estimator.sums
        return True, (
            f'state saved to {self.state_path}: {sums.count} samples / '
            f'{sums.duration:.1f} s of data'
        )


def saved_sign(path: str) -> tuple[float, bool]:
    """The sign the sums' samples were taken with (auto_sign) and whether it was settled:
    the meta ``data_sign`` of the state file (+1, not settled, when there is none)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            sign, settled = str(f['meta_data_sign']).split()
        return (-1.0 if float(sign) < 0 else 1.0), settled == '1'
    except Exception:  # noqa: BLE001 - a file without it
        return 1.0, False


def saved_stamp(path: str) -> int | None:
    """Stamp [ns] of the last sample in a state file: saved beside the sums as the meta
    ``last_sample`` (``Estimator.save`` stores meta ``k`` as the array ``meta_k``)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return int(str(f['meta_last_sample'])) or None
    except Exception:  # noqa: BLE001 - a file without it: the stamp is unknown
        return None
