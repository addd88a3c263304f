"""Record topics to a rosbag2 (MCAP) with the pure-Python ``rosbags`` writer.

There is no ros2bag on PyPI; ``rosbags`` writes rosbag2 files that ``ros2 bag``, PlotJuggler
and Foxglove open. Messages are taken as serialised CDR (``raw=True`` subscriptions), so
recording costs no deserialisation; they are deserialised later only for analysis.
"""

import os
import shutil
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message


def type_name(msg_type):
    """'sensor_msgs/msg/JointState' for the class sensor_msgs.msg.JointState."""
    module = msg_type.__module__.split('.')
    return f'{module[0]}/msg/{msg_type.__name__}'


class Recorder(Node):
    """Subscribe to ``topics`` [(name, type, qos)] and keep every message as raw CDR."""

    def __init__(self, topics, name='tyre_soil_recorder', **kwargs):
        super().__init__(name, **kwargs)
        self._types = {}
        self._resolved = {}
        self.messages = []          # (receive time ns on the node clock, wall ns, topic, raw)
        for topic, msg_type, qos in topics:
            resolved = self.resolve_topic_name(topic)
            self._resolved[topic] = resolved
            self._types[resolved] = msg_type
            self.create_subscription(msg_type, topic, self._callback(resolved), qos, raw=True)

    def _callback(self, topic):
        def store(raw):
            self.messages.append((self.get_clock().now().nanoseconds, time.time_ns(), topic,
                                  bytes(raw)))
        return store

    def decoded(self, topic):
        """[(wall receive ns, message)] of one topic (relative names are resolved)."""
        topic = self._resolved.get(topic, topic)
        msg_type = self._types[topic]
        return [(wall, deserialize_message(raw, msg_type))
                for _, wall, name, raw in self.messages if name == topic]

    def write_mcap(self, path):
        """Write everything received to a rosbag2 MCAP folder at ``path`` (replaced)."""
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        typestore = get_typestore(Stores.ROS2_JAZZY)
        if os.path.exists(path):
            shutil.rmtree(path)
        with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
            connections = {topic: writer.add_connection(topic, type_name(t), typestore=typestore)
                           for topic, t in self._types.items()}
            for stamp, _, topic, raw in sorted(self.messages, key=lambda m: m[0]):
                writer.write(connections[topic], stamp, raw)
        return path
