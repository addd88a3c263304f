"""Count messages on documented topics for a while (a probe run inside a network namespace).

    python probe_topics.py SECONDS TOPIC [TOPIC ...]   -> prints 'TOPIC COUNT' per topic
"""

import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

from tyre_soil_ros import interfaces as itf


def main():
    seconds = float(sys.argv[1])
    specs = {v[0]: v for v in vars(itf).values() if isinstance(v, tuple) and len(v) == 3}
    rclpy.init()
    node = rclpy.create_node('probe_topics')
    counts = {}
    for topic in sys.argv[2:]:
        name, msg_type, qos = specs[topic]
        counts[topic] = 0

        def count(_msg, topic=topic):
            counts[topic] += 1
        node.create_subscription(msg_type, name, count, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for topic, n in counts.items():
        print(topic, n)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
