"""rosbag2 recordings with numpy arrays in and out: read (indexed, salvaged), written, the
robot stack's messages."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fayet_ros._exports import lazy

if TYPE_CHECKING:
    from fayet_ros.bag.reader import (
        INERTIA_TYPE,
        POSE_TYPE,
        WRENCH_TYPE,
        Bag,
        BagError,
        Chunk,
        InertiaRecord,
        PoseArrays,
        Salvage,
        TopicInfo,
        WrenchArrays,
        iter_chunks,
        iter_raw,
        list_topics,
        read_inertia,
        salvage_report,
        time_range,
        write_bag,
    )
    from fayet_ros.bag.robot_messages import (
        JOINT_STATE_TYPE,
        ROBOT_DESCRIPTION,
        STRING_TYPE,
        TF_STATIC_TOPIC,
        TF_TOPIC,
        TF_TYPE,
        JointStateMessages,
        RobotChunk,
        iter_robot_chunks,
        read_string,
        write_robot_bag,
    )

__all__ = [
    'INERTIA_TYPE',
    'POSE_TYPE',
    'WRENCH_TYPE',
    'Bag',
    'BagError',
    'Chunk',
    'InertiaRecord',
    'PoseArrays',
    'Salvage',
    'TopicInfo',
    'WrenchArrays',
    'iter_chunks',
    'iter_raw',
    'list_topics',
    'read_inertia',
    'salvage_report',
    'time_range',
    'write_bag',
    'JOINT_STATE_TYPE',
    'TF_TYPE',
    'STRING_TYPE',
    'ROBOT_DESCRIPTION',
    'TF_TOPIC',
    'TF_STATIC_TOPIC',
    'JointStateMessages',
    'RobotChunk',
    'iter_robot_chunks',
    'read_string',
    'write_robot_bag',
]
__getattr__ = lazy(
    __name__,
    {
        'reader': [
            'INERTIA_TYPE',
            'POSE_TYPE',
            'WRENCH_TYPE',
            'Bag',
            'BagError',
            'Chunk',
            'InertiaRecord',
            'PoseArrays',
            'Salvage',
            'TopicInfo',
            'WrenchArrays',
            'iter_chunks',
            'iter_raw',
            'list_topics',
            'read_inertia',
            'salvage_report',
            'time_range',
            'write_bag',
        ],
        'robot_messages': [
            'JOINT_STATE_TYPE',
            'TF_TYPE',
            'STRING_TYPE',
            'ROBOT_DESCRIPTION',
            'TF_TOPIC',
            'TF_STATIC_TOPIC',
            'JointStateMessages',
            'RobotChunk',
            'iter_robot_chunks',
            'read_string',
            'write_robot_bag',
        ],
    },
)
