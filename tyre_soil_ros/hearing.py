"""A node's input subscriptions, subscribed to again when matched and silent.

The rule is :class:`~tyre_soil_ros.loop.hearing.HearingWatch` (ROS-free; why it exists is
in its module). A node that declares the ``resubscribe_after_s`` parameter creates a
:class:`Hearing` before its subscriptions; :func:`tyre_soil_ros.interfaces.subscription`
then creates each one through it. Every ``CHECK_PERIOD_S`` (steady clock) it reads each
subscription's matched publisher count; a stream that is due is destroyed and created again
with the same topic, QoS and callback, and a warning names it.
"""

from rclpy.clock import Clock, ClockType

from .loop.hearing import HearingWatch

#: The parameter (schemas.common.RESUBSCRIBE_PARAM).
PARAM = 'resubscribe_after_s'
#: Period of the check (s, steady clock): the resolution of ``resubscribe_after_s``.
CHECK_PERIOD_S = 0.5


class Hearing:
    """The watched subscriptions of ``node`` (``after_s``: the parameter's value)."""

    def __init__(self, node, after_s):
        self._node = node
        self.watch = HearingWatch(after_s)
        self._subs = {}           # stream name -> [Subscription, topic, callback, raw]
        node.create_timer(CHECK_PERIOD_S, self.check,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        node.add_post_set_parameters_callback(self._on_parameters)

    def subscribe(self, topic, callback, raw=False):
        """``node.create_subscription`` for an ``interfaces.Topic``, watched."""
        stream = self.watch.add(topic.name)

        def heard(msg):
            stream.count += 1
            return callback(msg)

        entry = [None, topic, heard, raw]
        entry[0] = self._create(entry)
        self._subs[topic.name] = entry
        return entry[0]

    def _create(self, entry):
        _, topic, callback, raw = entry
        return self._node.create_subscription(topic.type, topic.name, callback, topic.qos,
                                              raw=raw)

    def check(self, now_s=None):
        """Subscribe again to the streams that are due; returns their names."""
        if now_s is None:
            now_s = Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds * 1e-9
        publishers = {name: entry[0].get_publisher_count()
                      for name, entry in self._subs.items()}
        due = self.watch.check(now_s, publishers)
        for name in due:
            entry = self._subs[name]
            self._node.destroy_subscription(entry[0])
            entry[0] = self._create(entry)
            stream = self.watch.streams[name]
            self._node.get_logger().warning(
                f'{name}: {publishers[name]} matched publisher(s) and no message for '
                f'{stream.last_wait_s:g} s: subscribed to it again (time '
                f'{stream.resubscriptions}; a DDS reader can stay deaf after a restart, '
                'doc/robustness.md)')
        return due

    def values(self):
        """Diagnostics values: new subscriptions made, and the last one."""
        return {'resubscriptions': self.watch.resubscriptions,
                'last_resubscription': self.watch.last}

    def _on_parameters(self, parameters):
        for p in parameters:
            if p.name == PARAM:
                self.watch.set_after(p.value)
