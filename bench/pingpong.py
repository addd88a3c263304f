"""Minimal two-process ping-pong to compare rclpy executors (benchmark helper, issue 7).

    python bench/pingpong.py pong EXECUTOR
    python bench/pingpong.py ping EXECUTOR --rate 1000 --warmup 2 --duration 8

``ping`` publishes a stamped 3-joint JointState (the size of the package's mass topics) on
``bench/ping`` from a wall timer at ``--rate`` Hz; ``pong`` echoes each message unchanged on
``bench/pong``; ``ping`` takes the round trip as its clock now minus the echoed stamp (same
process clock, so no clock offset). After the window ``ping`` prints one JSON line with the
round-trip percentiles, messages sent/received, the timer's achieved rate and its own CPU.
Both processes spin as bench/run_node.py does: ``executor.spin()`` (single, multi) or a
``spin_once`` loop (events), in a thread of ``ping`` whose main thread keeps the window.
EXECUTOR is single | multi | events (EventsExecutor driven by spin_once).
"""

import argparse
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from run_node import EXECUTORS, make_executor, spin  # noqa: E402
from tyre_soil_ros.interfaces import RELIABLE  # noqa: E402


class Pong(Node):
    def __init__(self, **kwargs):
        super().__init__('bench_pong', **kwargs)
        self.pub = self.create_publisher(JointState, 'bench/pong', RELIABLE)
        self.create_subscription(JointState, 'bench/ping', self.pub.publish, RELIABLE)


class Ping(Node):
    def __init__(self, rate_hz, **kwargs):
        super().__init__('bench_ping', **kwargs)
        self.pub = self.create_publisher(JointState, 'bench/ping', RELIABLE)
        self.create_subscription(JointState, 'bench/pong', self.on_pong, RELIABLE)
        self.msg = JointState(name=['wheel', 'soil', 'subsoil'], position=[0.0] * 3,
                              velocity=[0.0] * 3, effort=[0.0] * 3)
        self.rtt_ns = []
        self.sent = 0
        self.window_ns = (0, 0)     # pings stamped in [start, end) are counted
        self.create_timer(1.0 / rate_hz, self.on_timer)

    def on_timer(self):
        now = self.get_clock().now()
        self.msg.header.stamp = now.to_msg()
        self.pub.publish(self.msg)
        if self.window_ns[0] <= now.nanoseconds < self.window_ns[1]:
            self.sent += 1

    def on_pong(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        # Only echoes of pings sent inside the window count (sent counts the same pings).
        if self.window_ns[0] <= stamp < self.window_ns[1]:
            self.rtt_ns.append(self.get_clock().now().nanoseconds - stamp)


def _spin_quietly(executor, kind):
    try:
        spin(executor, kind)
    except Exception:  # noqa: BLE001 - shutdown while spinning
        pass


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('role', choices=('ping', 'pong'))
    parser.add_argument('executor', choices=EXECUTORS)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--warmup', type=float, default=2.0)
    parser.add_argument('--duration', type=float, default=8.0)
    args, ros_args = parser.parse_known_args(argv)
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = Pong() if args.role == 'pong' else Ping(args.rate)
    executor = make_executor(args.executor)
    executor.add_node(node)
    thread = None
    try:
        if args.role == 'pong':
            spin(executor, args.executor)
            return 0
        # Spin as the nodes do (spin() for single/multi, a spin_once loop for events) in a
        # thread; this thread only keeps the time.
        thread = threading.Thread(target=_spin_quietly, args=(executor, args.executor),
                                  daemon=True)
        thread.start()
        time.sleep(args.warmup)
        start = node.get_clock().now().nanoseconds
        node.window_ns = (start, start + int(args.duration * 1e9))
        mark = (time.monotonic(), time.process_time())
        time.sleep(args.duration)
        wall = time.monotonic() - mark[0]
        cpu = time.process_time() - mark[1]
        time.sleep(0.1)     # let the last echoes of the window arrive
        rtt = np.asarray(node.rtt_ns, dtype=float) / 1e3
        out = {'executor': args.executor, 'rate_hz': args.rate, 'window_s': wall,
               'sent': node.sent, 'received': int(rtt.size),
               'timer_rate_hz': node.sent / wall, 'ping_cpu_fraction': cpu / wall}
        if rtt.size:
            out.update({f'rtt_p{q}_us': float(np.percentile(rtt, q)) for q in (50, 90, 99)})
            out['rtt_max_us'] = float(rtt.max())
        print(json.dumps(out), flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Shut down first so that the spinning thread returns, then destroy the node.
        rclpy.try_shutdown()
        if thread is not None:
            thread.join(2.0)
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001 - already gone with the context
            pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
