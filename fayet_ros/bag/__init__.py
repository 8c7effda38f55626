"""rosbag2 recordings with numpy arrays in and out: the topics of a bag, its messages chunk
by chunk (pose and wrench, or a robot stack's joint states and TF), read through one reader
(indexed MCAP, SQLite, salvage of damaged files), and written."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy_exports

if TYPE_CHECKING:  # the public names, imported on first use (fayet_ros._exports)
    from fayet_ros.bag.arrays import Chunk as Chunk
    from fayet_ros.bag.arrays import InertiaRecord as InertiaRecord
    from fayet_ros.bag.arrays import JointStateMessages as JointStateMessages
    from fayet_ros.bag.arrays import JointStates as JointStates
    from fayet_ros.bag.arrays import PoseArrays as PoseArrays
    from fayet_ros.bag.arrays import RobotChunk as RobotChunk
    from fayet_ros.bag.arrays import TfTransforms as TfTransforms
    from fayet_ros.bag.arrays import WrenchArrays as WrenchArrays
    from fayet_ros.bag.damage import (
        Salvage as Salvage,
    )
    from fayet_ros.bag.errors import BagError as BagError
    from fayet_ros.bag.errors import TopicInfo as TopicInfo
    from fayet_ros.bag.messages import INERTIA_TYPE as INERTIA_TYPE
    from fayet_ros.bag.messages import JOINT_STATE_TYPE as JOINT_STATE_TYPE
    from fayet_ros.bag.messages import POSE_TYPE as POSE_TYPE
    from fayet_ros.bag.messages import ROBOT_DESCRIPTION as ROBOT_DESCRIPTION
    from fayet_ros.bag.messages import STRING_TYPE as STRING_TYPE
    from fayet_ros.bag.messages import TF_STATIC_TOPIC as TF_STATIC_TOPIC
    from fayet_ros.bag.messages import TF_TOPIC as TF_TOPIC
    from fayet_ros.bag.messages import TF_TYPE as TF_TYPE
    from fayet_ros.bag.messages import WRENCH_TYPE as WRENCH_TYPE
    from fayet_ros.bag.reader import Bag as Bag
    from fayet_ros.bag.reader import iter_chunks as iter_chunks
    from fayet_ros.bag.reader import iter_raw as iter_raw
    from fayet_ros.bag.reader import list_topics as list_topics
    from fayet_ros.bag.reader import read_inertia as read_inertia
    from fayet_ros.bag.reader import salvage_report as salvage_report
    from fayet_ros.bag.reader import time_range as time_range
    from fayet_ros.bag.robot_messages import iter_robot_chunks as iter_robot_chunks
    from fayet_ros.bag.robot_messages import read_string as read_string
    from fayet_ros.bag.writer import write_bag as write_bag
    from fayet_ros.bag.writer import write_robot_bag as write_robot_bag

__all__, __getattr__ = lazy_exports(__name__, __file__)
