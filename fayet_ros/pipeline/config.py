"""What the pipeline is configured by (:class:`PipelineSettings`), the choices of ``bias`` and
``on_change``, and the error of settings that do not fit the data."""

from __future__ import annotations

from dataclasses import dataclass
import math

from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.preprocess.preprocessor import PreprocessSettings

__all__ = ['PipelineSettings', 'ON_CHANGE', 'BIAS_MODES', 'SettingsError', 'estimate_bias']


#: ``on_change`` settings: start a new estimate at a payload change, only say it, or do not
#: test for one
ON_CHANGE = ('reset', 'warn', 'off')


class SettingsError(ValueError):
    """The settings do not fit the data (e.g. a cutoff above the pose stream's Nyquist
    frequency); the message says what to change."""


@dataclass(frozen=True)
class PipelineSettings:
    """Everything the pipeline is configured by.

    - ``preprocess``, ``estimator``: the core's settings
    - ``window`` [s of data]: between two estimates; None = one estimate at each flush
    - ``min_duration`` [s of data]: in the sums before the first estimate
    - ``state_file``: path of the saved running sums; '' = none
    - ``state_period`` [s of data]: between two saves of the state file; 0 = every window
    - ``time_offset`` [s]: added to the wrench stamps to put them on the pose clock (a sensor
      whose stamps are 4 ms late: -0.004); with ``estimator.lag`` the rest is estimated
    - ``auto_sign``: the wrench's sign is decided from the data (on top of
      ``preprocess.wrench_sign``): a negative least-squares mass is impossible, so a sensor
      that reports the reaction (the sign of most F/T sensors) is recognised and flipped
    - ``screen``: samples whose residual at an estimate that fits is far above the noise
      for a sustained time (a contact) are kept out of the sums (:mod:`fayet_ros.core.fit`)
    - ``on_change``: at a payload change (the residual jumps and a new body explains it),
      ``reset`` closes the segment and starts a new estimate, ``warn`` says so and goes on,
      ``off`` does not test for one
    """

    preprocess: PreprocessSettings = PreprocessSettings()
    estimator: EstimatorSettings = EstimatorSettings()
    window: float | None = 1.0
    min_duration: float = 3.0
    state_file: str = ''
    state_period: float = 0.0
    auto_sign: bool = True
    time_offset: float = 0.0
    screen: bool = True
    on_change: str = 'reset'

    def __post_init__(self) -> None:
        if self.on_change not in ON_CHANGE:
            raise ValueError(
                f"Expected on_change 'reset', 'warn' or 'off', got {self.on_change!r}."
            )
        if self.window is not None and not (self.window > 0 and math.isfinite(self.window)):
            raise ValueError(f'Expected window > 0 s, got {self.window}.')
        if not (self.min_duration >= 0 and math.isfinite(self.min_duration)):
            raise ValueError(f'Expected min_duration >= 0 s, got {self.min_duration}.')
        if not (self.state_period >= 0 and math.isfinite(self.state_period)):
            raise ValueError(f'Expected state_period >= 0 s, got {self.state_period}.')
        half_life = self.estimator.half_life
        # with forgetting the sums hold at most half_life / ln 2 seconds of data
        if half_life > 0 and self.min_duration >= half_life / math.log(2):
            raise ValueError(
                f'Expected min_duration < half_life / ln 2 = {half_life / math.log(2):g} s '
                f'(the most data the forgetting keeps), got min_duration '
                f'{self.min_duration:g} s and half_life {half_life:g} s.'
            )

    @property
    def save_every(self) -> float:
        """Seconds of data between two saves of the state file."""
        if self.state_period > 0:
            return self.state_period
        return self.window if self.window is not None else math.inf

    def restarts(self, other: PipelineSettings) -> bool:
        """Whether changing from these settings to ``other`` restarts the sums (the model of
        the samples or the unknowns change)."""
        return (
            self.preprocess != other.preprocess
            or self.estimator.layout != other.estimator.layout
            or self.auto_sign != other.auto_sign
            or self.time_offset != other.time_offset
            or self.estimator.lag != other.estimator.lag
        )


#: ``bias`` settings: estimate the sensor's offset, assume none, or decide by the frame
BIAS_MODES = ('auto', 'estimate', 'zero')


def estimate_bias(mode: str, wrench_frame: str) -> bool:
    """Whether the sensor's bias is estimated: ``auto`` estimates it for body-frame wrenches
    (an F/T sensor) and not for world-frame ones (docs/method.md §3.12: a world-axis offset
    cannot be told from a constant applied force). ValueError for a mode that cannot be."""
    if mode not in BIAS_MODES:
        raise ValueError(f"Expected bias 'auto', 'estimate' or 'zero', got {mode!r}.")
    if mode == 'estimate' and wrench_frame == 'world':
        raise ValueError(
            'Expected bias zero or auto with world-frame wrenches: an offset in world axes '
            'cannot be told from a constant applied force (docs/method.md §3.12).'
        )
    return mode == 'estimate' or (mode == 'auto' and wrench_frame == 'body')
