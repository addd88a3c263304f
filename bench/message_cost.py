"""CPU of one received sensor message in a subscriber process, built or raw (serialized).

    python bench/message_cost.py [--seconds S]

A publisher process sends the estimator's four measurement-rate streams (sensors/wheel,
sensors/deflection, sensors/load, sensors/actuator_force) at 1 kHz each; a subscriber process
with no-op callbacks spins the EventsExecutor as node_main does, first with the messages built
by rclpy (a JointState / WrenchStamped per message), then raw (``raw=True``: the serialized
bytes, what the estimator takes and reads with conversions.cdr_*), each with the executor
driven by ``spin_once`` (back to Python after every callback) and as node_main drives it
(``spin_until_future_complete`` of a future that never completes, 0.1 s at a time: the
executor's C++ loop dispatches every event of that time). Printed: messages taken per second
and the subscriber's CPU (every thread: DDS, executor, callback) per message.
"""

import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import REPO  # noqa: E402

TOPICS = ('WHEEL_SENSOR', 'DEFLECTION_SENSOR', 'LOAD_SENSOR', 'ACTUATOR_FORCE_SENSOR')
#: Subscriber roles: (raw, batched).
ROLES = {'sub': (False, False), 'sub-raw': (True, False), 'sub-raw-batched': (True, True)}


def publisher(seconds):
    import rclpy
    from tyre_soil_ros import conversions as conv
    from tyre_soil_ros import interfaces as itf
    rclpy.init()
    node = rclpy.create_node('message_cost_pub')
    pubs = [itf.publisher(node, getattr(itf, t)) for t in TOPICS]
    stamp = conv.ns_to_stamp(1)
    msgs = [conv.make_joint_state(stamp, ['wheel'], [0.0], [0.0]),
            conv.make_joint_state(stamp, ['tyre_deflection'], [0.0], [0.0]),
            conv.make_force(stamp, 'wheel', 1.0), conv.make_force(stamp, 'wheel', 0.0)]
    t0, k = time.monotonic(), 0
    while time.monotonic() - t0 < seconds:
        k += 1
        delay = t0 + k * 1e-3 - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        for pub, msg in zip(pubs, msgs):
            pub.publish(msg)


def subscriber(raw, batched, seconds):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from tyre_soil_ros import interfaces as itf
    rclpy.init()
    node = rclpy.create_node('message_cost_sub')
    count = [0]

    def callback(_msg):
        count[0] += 1
    for name in TOPICS:
        topic = getattr(itf, name)
        node.create_subscription(topic.type, topic.name, callback, topic.qos, raw=raw)
    executor = EventsExecutor()
    executor.add_node(node)
    never = Future()
    start = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if start is None and count[0] > 1000:
            start = (time.monotonic(), sum(os.times()[:2]), count[0])
        if batched:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
        else:
            executor.spin_once(timeout_sec=0.1)
    wall = time.monotonic() - start[0]
    cpu = sum(os.times()[:2]) - start[1]
    n = count[0] - start[2]
    print(json.dumps({'raw': raw, 'batched': batched, 'messages_per_s': n / wall,
                      'cpu_cores': cpu / wall,
                      'us_per_message': 1e6 * cpu / max(n, 1)}))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('role', nargs='?', choices=('pub',) + tuple(ROLES))
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args(argv)
    if args.role == 'pub':
        return publisher(args.seconds)
    if args.role:
        return subscriber(*ROLES[args.role], seconds=args.seconds)
    env = dict(os.environ, PYTHONPATH=REPO)
    env.setdefault('ROS_DOMAIN_ID', '94')
    me = os.path.abspath(__file__)
    for role in ROLES:
        sub = subprocess.Popen([sys.executable, me, role, '--seconds', str(args.seconds + 2)],
                               env=env, stdout=subprocess.PIPE, text=True)
        time.sleep(1.5)
        subprocess.run([sys.executable, me, 'pub', '--seconds', str(args.seconds + 1)],
                       env=env, check=True)
        out, _ = sub.communicate(timeout=60)
        r = json.loads(out.strip().splitlines()[-1])
        label = ('raw (serialized)' if r['raw'] else 'built message') + (
            ', C++ loop' if r['batched'] else ', spin_once')
        print(f'{label:30s} '
              f'{r["messages_per_s"]:6.0f} msg/s  {r["cpu_cores"]:.3f} core  '
              f'{r["us_per_message"]:5.1f} us/message  (load {os.getloadavg()[0]:.1f})')
    return None


if __name__ == '__main__':
    main()
