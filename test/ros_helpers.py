"""Helpers for ROS tests: isolated domains, real node processes, an in-process test peer.

Every ROS test gets its own ROS_DOMAIN_ID and localhost-only discovery; node processes run in
their own process group and are killed as a group on timeout, so nothing is left behind.
"""

import itertools
import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

from repo_paths import REPO  # noqa: E402,F401

# TEST_DOMAIN_BASE/TEST_DOMAIN_SPAN let parallel test runs use disjoint domain ranges.
_BASE = int(os.environ.get('TEST_DOMAIN_BASE', '20'))
_SPAN = int(os.environ.get('TEST_DOMAIN_SPAN', '82'))
#: The largest domain ID whose DDS ports fit in 16 bits (ROS 2 docs, "The ROS_DOMAIN_ID").
#: IDs above 101 have ports inside Linux's default ephemeral range (32768-60999), where another
#: socket may hold one; Fast DDS then takes the next participant index, so they work.
MAX_DOMAIN_ID = 232
if not (0 <= _BASE and 1 <= _SPAN and _BASE + _SPAN - 1 <= MAX_DOMAIN_ID):
    # Refused, not clamped: clamping merged every range above the limit into one domain, and
    # test runs given disjoint ranges then talked to each other's nodes.
    raise ValueError(f'TEST_DOMAIN_BASE={_BASE}, TEST_DOMAIN_SPAN={_SPAN}: the domain IDs '
                     f'must lie in [0, {MAX_DOMAIN_ID}]')
_DOMAINS = itertools.count(os.getpid() % _SPAN)


# -- hard timeouts, from measured start-up ---------------------------------------------------
# The slowest node start-up (exec to spinning: imports, rclpy.init, construction) measured on
# this 2-core machine with a CPU hog on one core and other test runs beside it (load average
# 15.7): the estimator, 25.1 s of wall time for 1.44 s of CPU (median of 5 processes,
# `bench/bench_startup.py --repeats 5`); the simulator 2.2 s, the controller 8.1 s. DDS
# discovery and the first messages come on top (restart to a closed loop, start-up included:
# 1.1-4.4 s at load averages up to 5, doc/robustness.md).
STARTUP_S = 25.0
#: A loop (its processes started together) or a restarted node reaching the state a test waits
#: for (the first closed loop, a node's first messages): three of the slowest start-ups
#: measured, plus 15 s for discovery and the first messages.
START_TIMEOUT_S = 3 * STARTUP_S + 15.0
#: A running process reacting: its next /diagnostics (1 s period, wall clock), a timer, the
#: discovery of a new endpoint or service, the answer to a request. Waits of 5 s for these
#: timed out at a load average of 14-17 (a node starved of CPU runs its timers late): thirty
#: seconds, six times that.
REACT_TIMEOUT_S = 30.0


def next_domain_id():
    """A fresh ROS_DOMAIN_ID in [base, base + span) for each call."""
    return _BASE + next(_DOMAINS) % _SPAN


def deep(qos, depth=5000):
    """``qos`` (a topic's profile) with a KEEP_LAST history of ``depth``: DDS fills a test
    reader's queue from its own threads while the test, spinning in Python on a loaded
    machine, takes the messages late; at a topic's depth of 5-10 it would measure its own
    queue overflowing."""
    from rclpy.qos import HistoryPolicy, QoSProfile
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=qos.reliability,
                      durability=qos.durability)


def config_file(name):
    """Path of a file in the repository's config/ folder."""
    return os.path.join(REPO, 'config', name)


def ros_env(domain_id, **extra):
    """Environment for a node process on ``domain_id``: localhost discovery, whose
    transports rmw_fastrtps sets itself (shared memory and UDPv4, discovery by unicast to
    127.0.0.1; it ignores ``FASTDDS_BUILTIN_TRANSPORTS`` then), the product's."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1',
               RCUTILS_LOGGING_BUFFERED_STREAM='0')
    env.setdefault('ROS_LOG_DIR', os.path.join(os.getcwd(), 'build', 'ros_log'))
    env.update({k: str(v) for k, v in extra.items()})
    return env


def executable(name):
    """Path of an installed executable: <prefix>/lib/tyre_soil_ros/<name> (as ros2 run)."""
    path = os.path.join(sys.prefix, 'lib', 'tyre_soil_ros', name)
    if not os.path.exists(path):
        path = os.path.join(sys.prefix, 'bin', name)
    return path


class NodeProcess:
    """A real node executable started in its own process group; use as a context manager."""

    def __init__(self, name, args=(), domain_id=0, env=None, log_path=None,
                 sigint_ignored=False):
        self.name = name
        # As a background job of a non-interactive shell starts it (inherited SIG_IGN).
        self._preexec = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) \
            if sigint_ignored else None
        self.cmd = [executable(name), *args]
        self.env = ros_env(domain_id, **(env or {}))
        self.log_path = log_path
        self.proc = None
        self._log = None

    def start(self):
        self._log = open(self.log_path, 'wb') if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=self._preexec)
        return self

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout=5.0):
        """SIGINT, then SIGKILL the whole group if it does not exit within ``timeout``."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
            except ProcessLookupError:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(5.0)
        if self._log not in (None, subprocess.DEVNULL):
            self._log.close()
        return self.proc.returncode

    def kill9(self):
        """Kill the process group at once (a dying node)."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(5.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


class Peer:
    """An in-process rclpy node on a private Context, driven by spin_once with deadlines."""

    def __init__(self, domain_id, name='test_peer'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds):
        """Process callbacks for ``seconds`` of wall time."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, predicate, timeout):
        """Process callbacks until ``predicate()`` is true; return whether it became true."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def collect(self, topic, msg_type, qos, store=None):
        """Subscribe and append every message to a list (returned)."""
        store = [] if store is None else store
        self.node.create_subscription(msg_type, topic, store.append, qos)
        return store

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class InProcessNode:
    """A node of the package on its own Context, a Peer beside it with publishers of the
    node's inputs, both spun by :meth:`spin_until`. Subclass it for a node's test harness."""

    def __init__(self, domain_id, node_class, parameters=(), inputs=()):
        from tyre_soil_ros import interfaces as itf
        self.peer = Peer(domain_id)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = node_class(context=self.context, parameter_overrides=list(parameters))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pub = {key: itf.publisher(self.peer.node, topic) for key, topic in inputs}

    def spin_until(self, predicate, timeout):
        """Spin the node and the Peer until ``predicate()``; return whether it became true."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.005)
            self.peer.executor.spin_once(timeout_sec=0.005)
        return bool(predicate())

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.peer.close()
