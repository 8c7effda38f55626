"""``~/save`` of ``fayet_node``: the current estimate written as URDF, ros2_control YAML and
JSON, only in the output folder fixed at start-up (:mod:`fayet_ros.pipeline.saving`)."""

from __future__ import annotations

from fayet_ros.pipeline import saving
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.parameters import NodeSettings
from fayet_ros.report.export import saved_texts
from fayet_ros.robot.live import LiveJointStates

__all__ = ['save_estimate']


def save_estimate(
    identifier: Identifier,
    settings: NodeSettings,
    *,
    robot: LiveJointStates | None,
    sensor_frame: str,
    node_name: str,
) -> tuple[bool, str]:
    """(saved, what was written or why not): ``<prefix>.urdf``, ``.yaml``, ``.json`` of the
    identifier's estimate, the prefix in ``settings.output_dir``
    (:func:`fayet_ros.pipeline.saving.save_prefix`: ``save_path``, or named after the state
    file or the node, ``node_name``)."""
    estimate = identifier.estimate
    if estimate is None or estimate.parameters is None:
        return False, f'no estimate to save ({identifier.no_estimate})'
    if estimate.withheld:
        return False, f'not identified yet ({", ".join(estimate.withheld)}): nothing saved'
    texts = saved_texts(
        estimate,
        identifier.settings,
        link_name=settings.link_name,
        sensor_frame=sensor_frame,
        world_frame=robot.poses.chain.base if robot and robot.poses else 'world',
        sensor_in_body=robot.wrench.X if robot and robot.wrench else None,
    )
    output_dir = settings.output_dir
    prefix = f'{output_dir}/{node_name}'
    try:
        prefix = saving.save_prefix(
            settings.save_path,
            output_dir=output_dir,
            state_file=identifier.state_path or '',
            node_name=node_name,
        )
        written = saving.write_files(prefix, texts, output_dir=output_dir)
    except saving.SaveError as err:
        return False, f'nothing saved: {err}'
    except OSError as err:
        where = f' ({err.filename})' if err.filename else ''
        return False, f'cannot write {prefix}.*: {err.strerror or err}{where}'
    return True, f'wrote {", ".join(written[:-1])} and {written[-1]}'
