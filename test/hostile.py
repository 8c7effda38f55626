"""Another participant on fayet_node's domain (run by test_node_security.py as a process of
its own): ``python test/hostile.py NAMESPACE``. Once the node's subscriptions match (it says
``matched``), it sends what each line on stdin asks for and says ``sent WHAT``:
``oversized0`` / ``oversized1``: a robot description above max_description_size (13 MB of
600 000 links, as issue 21's; one just above the limit); ``absurd``: three JointStates of 10^6
names and three wrenches with a 1 MB frame_id; ``flood``: eight valid 1 MB descriptions back
to back (the arm's chain in a robot of 1 500 more links, named hostile_0 .. hostile_7)."""

from __future__ import annotations

import os
import sys

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

from geometry_msgs.msg import WrenchStamped  # noqa: E402
import rclpy  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_saving import big_urdf  # noqa: E402

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
ACKED = Duration(seconds=120)
LIMIT = 2_000_000  # fayet_node's default max_description_size (test_node_security checks it)


def oversized() -> list[str]:
    """13 MB of 600 000 links (as issue 21's 15 MB), and one just above the limit."""
    links = ''.join(f'<link name="l{i}"/>' for i in range(600_000))
    return [
        big_urdf(0).replace('</robot>', links + '</robot>'),
        big_urdf(0).replace('</robot>', ' ' * LIMIT + '</robot>'),
    ]


def flood() -> list[str]:
    return [big_urdf(1500).replace('name="ur5e_ft"', f'name="hostile_{i}"') for i in range(8)]


def main(ns: str) -> int:
    rclpy.init()
    try:
        node = rclpy.create_node('hostile', namespace=ns)
        description = node.create_publisher(String, 'robot_description', LATCHED)
        joint_states = node.create_publisher(JointState, 'joint_states', RELIABLE)
        wrench_pub = node.create_publisher(WrenchStamped, 'wrench', RELIABLE)
        big, many = oversized(), flood()
        absurd = JointState(name=['j'] * 1_000_000)
        wrench = WrenchStamped()
        wrench.header.frame_id = 'x' * 1_000_000
        pubs = (description, joint_states, wrench_pub)
        while not all(p.get_subscription_count() >= 1 for p in pubs):
            rclpy.spin_once(node, timeout_sec=0.1)
        print('matched', flush=True)
        for command in sys.stdin:  # one part at a time, when the test says
            command = command.strip()
            if command.startswith('oversized'):
                description.publish(String(data=big[int(command[-1])]))
                acked = description.wait_for_all_acked(ACKED)
            elif command == 'absurd':
                for _ in range(3):
                    joint_states.publish(absurd)
                    wrench_pub.publish(wrench)
                acked = joint_states.wait_for_all_acked(ACKED)
                acked &= wrench_pub.wait_for_all_acked(ACKED)
            elif command == 'flood':
                for text in many:  # back to back
                    description.publish(String(data=text))
                acked = description.wait_for_all_acked(ACKED)
            else:
                break
            print(f'sent {command}' if acked else f'error: {command} not delivered', flush=True)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
