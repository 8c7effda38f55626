"""The analytic simulator: motions, Newton–Euler, sampling and noise, the sensor, contacts,
damage, the scenarios (paper, payload, tools, arm)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy_exports

if TYPE_CHECKING:  # the public names, imported on first use (fayet_ros._exports)
    from fayet_ros.sim.arm import ARM_NOISY as ARM_NOISY
    from fayet_ros.sim.arm import ARM_SENSOR as ARM_SENSOR
    from fayet_ros.sim.arm import JOINT_NAMES as JOINT_NAMES
    from fayet_ros.sim.arm import SENSOR as SENSOR
    from fayet_ros.sim.arm import UR5E_DH as UR5E_DH
    from fayet_ros.sim.arm import WORLD as WORLD
    from fayet_ros.sim.arm import ArmNoise as ArmNoise
    from fayet_ros.sim.arm import ArmRecording as ArmRecording
    from fayet_ros.sim.arm import ArmSetup as ArmSetup
    from fayet_ros.sim.arm import FourierTrajectory as FourierTrajectory
    from fayet_ros.sim.arm import JointMotion as JointMotion
    from fayet_ros.sim.arm import SplineTrajectory as SplineTrajectory
    from fayet_ros.sim.arm import arm_experiment as arm_experiment
    from fayet_ros.sim.arm import arm_payload as arm_payload
    from fayet_ros.sim.arm import dh_transforms as dh_transforms
    from fayet_ros.sim.arm import sensor_motion as sensor_motion
    from fayet_ros.sim.arm import tf_of_joint_states as tf_of_joint_states
    from fayet_ros.sim.arm import urdf_text as urdf_text
    from fayet_ros.sim.contacts import CONTACT_RAMP as CONTACT_RAMP
    from fayet_ros.sim.contacts import Contact as Contact
    from fayet_ros.sim.contacts import contact_wrench_at as contact_wrench_at
    from fayet_ros.sim.contacts import pushes as pushes
    from fayet_ros.sim.contacts import with_contacts as with_contacts
    from fayet_ros.sim.defects import DamagedStreams as DamagedStreams
    from fayet_ros.sim.defects import damage as damage
    from fayet_ros.sim.dynamics import constant_force_motion as constant_force_motion
    from fayet_ros.sim.dynamics import inverse_dynamics as inverse_dynamics
    from fayet_ros.sim.motions import MotionSamples as MotionSamples
    from fayet_ros.sim.motions import StopAndGo as StopAndGo
    from fayet_ros.sim.motions import SumOfSines as SumOfSines
    from fayet_ros.sim.motions import stop_and_go as stop_and_go
    from fayet_ros.sim.paper import PAPER_FORCE_DIRECTION as PAPER_FORCE_DIRECTION
    from fayet_ros.sim.paper import PAPER_FORCES as PAPER_FORCES
    from fayet_ros.sim.paper import paper_experiment as paper_experiment
    from fayet_ros.sim.paper import paper_parallelepiped as paper_parallelepiped
    from fayet_ros.sim.payload import payload_body as payload_body
    from fayet_ros.sim.payload import payload_body_plus as payload_body_plus
    from fayet_ros.sim.payload import payload_experiment as payload_experiment
    from fayet_ros.sim.payload import stop_and_go_experiment as stop_and_go_experiment
    from fayet_ros.sim.recording import NOISY as NOISY
    from fayet_ros.sim.recording import STAMP_ORIGIN_NS as STAMP_ORIGIN_NS
    from fayet_ros.sim.recording import Noise as Noise
    from fayet_ros.sim.recording import Recording as Recording
    from fayet_ros.sim.recording import record as record
    from fayet_ros.sim.sensor import Sensor as Sensor
    from fayet_ros.sim.sensor import measured as measured
    from fayet_ros.sim.sensor import quantise as quantise
    from fayet_ros.sim.tools import TOOLS as TOOLS
    from fayet_ros.sim.tools import Part as Part
    from fayet_ros.sim.tools import Tool as Tool
    from fayet_ros.sim.tools import light_tool_body as light_tool_body
    from fayet_ros.sim.tools import needle_file_body as needle_file_body

__all__, __getattr__ = lazy_exports(__name__, __file__)
