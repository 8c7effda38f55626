"""rosbag2 recordings with numpy arrays in and out: the topics of a bag, its messages chunk
by chunk (pose and wrench, or a robot stack's joint states and TF), read through one reader
(indexed MCAP, SQLite, salvage of damaged files), and written."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy

if TYPE_CHECKING:
    from fayet_ros.bag.arrays import (
        Chunk,
        InertiaRecord,
        JointStateMessages,
        JointStates,
        PoseArrays,
        RobotChunk,
        TfTransforms,
        WrenchArrays,
    )
    from fayet_ros.bag.damage import (
        Salvage,
    )
    from fayet_ros.bag.errors import (
        BagError,
        TopicInfo,
    )
    from fayet_ros.bag.messages import (
        INERTIA_TYPE,
        JOINT_STATE_TYPE,
        POSE_TYPE,
        ROBOT_DESCRIPTION,
        STRING_TYPE,
        TF_STATIC_TOPIC,
        TF_TOPIC,
        TF_TYPE,
        WRENCH_TYPE,
    )
    from fayet_ros.bag.reader import (
        Bag,
        iter_chunks,
        iter_raw,
        list_topics,
        read_inertia,
        salvage_report,
        time_range,
    )
    from fayet_ros.bag.robot_messages import (
        iter_robot_chunks,
        read_string,
    )
    from fayet_ros.bag.writer import (
        write_bag,
        write_robot_bag,
    )

__all__ = [
    'Chunk',
    'InertiaRecord',
    'JointStateMessages',
    'JointStates',
    'PoseArrays',
    'RobotChunk',
    'TfTransforms',
    'WrenchArrays',
    'Salvage',
    'BagError',
    'TopicInfo',
    'INERTIA_TYPE',
    'JOINT_STATE_TYPE',
    'POSE_TYPE',
    'ROBOT_DESCRIPTION',
    'STRING_TYPE',
    'TF_STATIC_TOPIC',
    'TF_TOPIC',
    'TF_TYPE',
    'WRENCH_TYPE',
    'Bag',
    'iter_chunks',
    'iter_raw',
    'list_topics',
    'read_inertia',
    'salvage_report',
    'time_range',
    'iter_robot_chunks',
    'read_string',
    'write_bag',
    'write_robot_bag',
]
__getattr__ = lazy(
    __name__,
    {
        'arrays': [
            'Chunk',
            'InertiaRecord',
            'JointStateMessages',
            'JointStates',
            'PoseArrays',
            'RobotChunk',
            'TfTransforms',
            'WrenchArrays',
        ],
        'damage': [
            'Salvage',
        ],
        'errors': [
            'BagError',
            'TopicInfo',
        ],
        'messages': [
            'INERTIA_TYPE',
            'JOINT_STATE_TYPE',
            'POSE_TYPE',
            'ROBOT_DESCRIPTION',
            'STRING_TYPE',
            'TF_STATIC_TOPIC',
            'TF_TOPIC',
            'TF_TYPE',
            'WRENCH_TYPE',
        ],
        'reader': [
            'Bag',
            'iter_chunks',
            'iter_raw',
            'list_topics',
            'read_inertia',
            'salvage_report',
            'time_range',
        ],
        'robot_messages': [
            'iter_robot_chunks',
            'read_string',
        ],
        'writer': [
            'write_bag',
            'write_robot_bag',
        ],
    },
)
