"""hearing.Hearing on a real node over DDS: the controller, in-process, with a Peer whose
estimate publishers are matched and silent. It subscribes to those two streams again (and
not to the ones nobody publishes), the new subscriptions receive, a stream that flows is left
alone, and the parameter disables it at runtime. Why it exists: loop/hearing.py."""

import time

from rclpy.parameter import Parameter

from ros_helpers import InProcessNode
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.controller_node import ControllerNode
from tyre_soil_ros.hearing import CHECK_PERIOD_S

AFTER_S = 1.0
#: Bound for a new subscription: the wait, one check period for the silence to start and one
#: to see it end, plus the Peer's matching (< 1 s here even at a load average of 8) and a
#: margin of 3x for a busy machine.
RESUBSCRIBE_TIMEOUT_S = 3.0 * (AFTER_S + 2 * CHECK_PERIOD_S + 1.0)
ESTIMATES = ('estimate/sinkage', 'estimate/deflection')


def estimate(value=0.05):
    return conv.make_scalar(conv.ns_to_stamp(time.time_ns()), 'wheel', value, 0.001, 1.0)


def test_matched_silent_estimates_are_subscribed_again_and_then_heard(domain_id):
    h = InProcessNode(domain_id, ControllerNode,
                      [Parameter('resubscribe_after_s', value=AFTER_S)],
                      inputs=[('sinkage', itf.ESTIMATE_SINKAGE),
                              ('deflection', itf.ESTIMATE_DEFLECTION)])
    try:
        watch = h.node.hearing.watch
        streams = watch.streams
        assert set(ESTIMATES) <= set(streams)          # every input is watched
        assert h.spin_until(lambda: all(streams[n].resubscriptions >= 1 for n in ESTIMATES),
                            RESUBSCRIBE_TIMEOUT_S), {n: s.resubscriptions
                                                     for n, s in streams.items()}
        # Nobody publishes load, actuator force or pressure: not deaf, never subscribed again.
        assert all(s.resubscriptions == 0 for n, s in streams.items() if n not in ESTIMATES)
        values = dict((kv.key, kv.value) for kv in h.node.diagnostic_status().values)
        assert int(values['resubscriptions']) >= 2
        assert values['last_resubscription'].startswith(ESTIMATES)

        # The new subscriptions receive (publications before the Peer matches them are lost:
        # sent again at every spin).
        def heard():
            h.pub['sinkage'].publish(estimate())
            h.pub['deflection'].publish(estimate())
            return all(streams[n].count > 0 for n in ESTIMATES)
        counts = {n: streams[n].count for n in ESTIMATES}
        assert h.spin_until(heard, RESUBSCRIBE_TIMEOUT_S), counts
        # Flowing streams are left alone for many waits.
        before = {n: streams[n].resubscriptions for n in ESTIMATES}
        deadline = time.monotonic() + 4 * AFTER_S
        h.spin_until(lambda: heard() and time.monotonic() > deadline, 8 * AFTER_S + 10.0)
        assert {n: streams[n].resubscriptions for n in ESTIMATES} == before

        # 0 disables it: silence again, and no new subscription for several waits.
        h.node.set_parameters([Parameter('resubscribe_after_s', value=0.0)])
        assert watch.after_s == 0.0
        total = watch.resubscriptions
        deadline = time.monotonic() + 4 * AFTER_S
        h.spin_until(lambda: time.monotonic() > deadline, 8 * AFTER_S + 10.0)
        assert watch.resubscriptions == total
    finally:
        h.close()
