"""The analytic simulator: motions, Newton–Euler, sampling and noise, the sensor, contacts,
damage, the scenarios (paper, payload, tools, arm)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy

if TYPE_CHECKING:  # the names of _WHERE, for the type checker
    from fayet_ros.sim.arm import (  # noqa: F401
        ARM_NOISY,
        ARM_SENSOR,
        JOINT_NAMES,
        SENSOR,
        UR5E_DH,
        WORLD,
        ArmNoise,
        ArmRecording,
        ArmSetup,
        FourierTrajectory,
        JointMotion,
        SplineTrajectory,
        arm_experiment,
        arm_payload,
        dh_transforms,
        sensor_motion,
        tf_of_joint_states,
        urdf_text,
    )
    from fayet_ros.sim.contacts import (  # noqa: F401
        CONTACT_RAMP,
        Contact,
        contact_wrench_at,
        pushes,
        with_contacts,
    )
    from fayet_ros.sim.defects import DamagedStreams, damage  # noqa: F401
    from fayet_ros.sim.dynamics import constant_force_motion, inverse_dynamics  # noqa: F401
    from fayet_ros.sim.motions import MotionSamples, StopAndGo, SumOfSines, stop_and_go  # noqa: F401
    from fayet_ros.sim.paper import (  # noqa: F401
        PAPER_FORCE_DIRECTION,
        PAPER_FORCES,
        paper_experiment,
        paper_parallelepiped,
    )
    from fayet_ros.sim.payload import (  # noqa: F401
        payload_body,
        payload_body_plus,
        payload_experiment,
        stop_and_go_experiment,
    )
    from fayet_ros.sim.recording import NOISY, STAMP_ORIGIN_NS, Noise, Recording, record  # noqa: F401
    from fayet_ros.sim.sensor import Sensor, measured, quantise  # noqa: F401
    from fayet_ros.sim.tools import TOOLS, Part, Tool, light_tool_body, needle_file_body  # noqa: F401

#: module -> the public names it defines (imported when first asked for)
_WHERE = {
    'motions': ['SumOfSines', 'MotionSamples', 'StopAndGo', 'stop_and_go'],
    'dynamics': ['inverse_dynamics', 'constant_force_motion'],
    'recording': ['Noise', 'NOISY', 'Recording', 'record', 'STAMP_ORIGIN_NS'],
    'sensor': ['Sensor', 'measured', 'quantise'],
    'paper': ['PAPER_FORCE_DIRECTION', 'PAPER_FORCES', 'paper_parallelepiped', 'paper_experiment'],
    'payload': [
        'payload_body',
        'payload_body_plus',
        'payload_experiment',
        'stop_and_go_experiment',
    ],
    'contacts': ['Contact', 'CONTACT_RAMP', 'contact_wrench_at', 'with_contacts', 'pushes'],
    'defects': ['DamagedStreams', 'damage'],
    'tools': ['Part', 'Tool', 'TOOLS', 'light_tool_body', 'needle_file_body'],
    'arm': [
        'UR5E_DH',
        'JOINT_NAMES',
        'WORLD',
        'SENSOR',
        'ArmSetup',
        'FourierTrajectory',
        'JointMotion',
        'SplineTrajectory',
        'ArmRecording',
        'ArmNoise',
        'ARM_NOISY',
        'ARM_SENSOR',
        'urdf_text',
        'dh_transforms',
        'sensor_motion',
        'arm_payload',
        'arm_experiment',
        'tf_of_joint_states',
    ],
}
__all__ = [name for names in _WHERE.values() for name in names]
__getattr__ = lazy(__name__, _WHERE)
