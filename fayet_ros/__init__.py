"""fayet_ros: the ten inertia parameters of a rigid body (mass, centre of mass, inertia
tensor) identified from its motion and the wrench on it, by the Fayet global inertia tensor.

The names a Python user needs are exported here, each imported when first used (importing
``fayet_ros`` costs nothing): identify a bag (:func:`identify_bag`), stream arrays through
the pipeline (:class:`Identifier`), or drive the numeric core (:class:`Estimator`). The
layers behind them are in docs/architecture.md; the console scripts in ``fayet_ros.console``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy

if TYPE_CHECKING:
    from fayet_ros.core.estimator import Estimator, EstimatorSettings
    from fayet_ros.core.inertia import InertialParameters, pseudo_inertia
    from fayet_ros.pipeline.config import PipelineSettings, SettingsError
    from fayet_ros.pipeline.estimate import Estimate
    from fayet_ros.pipeline.identification import Identification, RecordingError
    from fayet_ros.pipeline.identifier import Identifier
    from fayet_ros.pipeline.offline import OFFLINE, identify_bag
    from fayet_ros.pipeline.robot_input import RobotInput
    from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
    from fayet_ros.preprocess.preprocessor import PreprocessSettings
    from fayet_ros.report.as_json import identification_json

__version__ = '0.1.0'

_WHERE = {
    'pipeline.offline': ['identify_bag', 'OFFLINE'],
    'pipeline.identification': ['Identification', 'RecordingError'],
    'pipeline.robot_input': ['RobotInput'],
    'pipeline.identifier': ['Identifier'],
    'pipeline.config': ['PipelineSettings', 'SettingsError'],
    'pipeline.estimate': ['Estimate'],
    'preprocess.preprocessor': ['PreprocessSettings'],
    'preprocess.batches': ['PoseBatch', 'WrenchBatch'],
    'core.estimator': ['Estimator', 'EstimatorSettings'],
    'core.inertia': ['InertialParameters', 'pseudo_inertia'],
    'report.as_json': ['identification_json'],
}
__all__ = [
    'Estimate',
    'Estimator',
    'EstimatorSettings',
    'Identification',
    'Identifier',
    'InertialParameters',
    'OFFLINE',
    'PipelineSettings',
    'PoseBatch',
    'PreprocessSettings',
    'RecordingError',
    'RobotInput',
    'SettingsError',
    'WrenchBatch',
    'identification_json',
    'identify_bag',
    'pseudo_inertia',
]
__getattr__ = lazy(__name__, _WHERE)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
