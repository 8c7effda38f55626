"""fayet_ros: the ten inertia parameters of a rigid body (mass, centre of mass, inertia
tensor) identified from its motion and the wrench on it, by the Fayet global inertia tensor.

The names a Python user needs are exported here, each imported when first used (importing
``fayet_ros`` costs nothing): identify a bag (:func:`identify_bag`), stream arrays through
the pipeline (:class:`Identifier`), or drive the numeric core (:class:`Estimator`). The
layers behind them are in docs/architecture.md; the console scripts in ``fayet_ros.console``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy_exports

if TYPE_CHECKING:  # the public names, imported on first use (fayet_ros._exports)
    from fayet_ros.core.estimator import Estimator as Estimator
    from fayet_ros.core.estimator import EstimatorSettings as EstimatorSettings
    from fayet_ros.core.inertia import InertialParameters as InertialParameters
    from fayet_ros.core.inertia import pseudo_inertia as pseudo_inertia
    from fayet_ros.pipeline.config import PipelineSettings as PipelineSettings
    from fayet_ros.pipeline.config import SettingsError as SettingsError
    from fayet_ros.pipeline.estimate import (
        Estimate as Estimate,
    )
    from fayet_ros.pipeline.identification import Identification as Identification
    from fayet_ros.pipeline.identification import RecordingError as RecordingError
    from fayet_ros.pipeline.identifier import (
        Identifier as Identifier,
    )
    from fayet_ros.pipeline.offline import OFFLINE as OFFLINE
    from fayet_ros.pipeline.offline import identify_bag as identify_bag
    from fayet_ros.pipeline.robot_input import (
        RobotInput as RobotInput,
    )
    from fayet_ros.preprocess.batches import PoseBatch as PoseBatch
    from fayet_ros.preprocess.batches import WrenchBatch as WrenchBatch
    from fayet_ros.preprocess.preprocessor import (
        PreprocessSettings as PreprocessSettings,
    )
    from fayet_ros.report.as_json import (
        identification_json as identification_json,
    )

__version__ = '0.1.0'
__all__, __getattr__ = lazy_exports(__name__, __file__)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
