"""The ``main()`` shared by the three nodes: init, build, spin with the chosen executor, exit.

The executor is each node's read-only ``executor`` parameter:

* ``events`` (default): ``rclpy.experimental.EventsExecutor`` (its ``spin()`` busy-hangs
  with the PyPI Jazzy wheels), driven by ``spin_until_future_complete`` on a future that
  never completes, 0.1 s at a time: the executor's C++ loop then dispatches every event of
  that time itself, where ``spin_once`` returns to Python (and asks ``Context.ok()``) after
  each one, a few microseconds per message (``bench/message_cost.py``). Measured by
  ``bench/bench_ros_loop.py`` and ``bench/pingpong.py`` on this 2-core machine: the lowest
  median round trip (0.44 against 0.75 ms for SingleThreaded), about half the CPU, and the
  highest simulator step rate at 1 kHz (doc/benchmarks.md).
* ``single``: ``SingleThreadedExecutor.spin()``, rclpy's reference executor.

MultiThreaded is not offered: it could not hold a 1 kHz timer here (285-433 Hz).

Once built, the node's heap is frozen for the garbage collector (:func:`freeze_heap`):
a full collection no longer stops a callback for tens of milliseconds. With a
``realtime_priority`` parameter above 0 every thread of the process is then put under
SCHED_FIFO at that priority (:func:`apply_realtime_priority`).

Signals: rclpy's own handlers are not installed. SIGINT and SIGTERM only set a flag that the
spin loop checks at least every 0.1 s (between callbacks), so a callback is never interrupted
half-way (with rclpy's handlers, a Ctrl-C landing in the simulator's timer callback was logged
as a FATAL exception and its last publications failed on an invalid context); then the node is
destroyed and the context shut down in order.
"""

import gc
import os
import signal
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

# Only rclpy before the node's own module: Start makes the DDS participant right after it
# (the executor parameter's choices are schemas.common.EXECUTORS).
from .loop.actions import Event
from .loop.deafness import DeafWatch, EXIT_DEAF

#: The parameter of a node that exits when deaf (schemas.common.DEAF_EXIT_PARAM), the period
#: of its check (s, steady clock) and the mark it leaves in ``stop``.
DEAF_PARAM = 'deaf_exit_s'
DEAF_CHECK_PERIOD_S = 1.0
DEAF = 'deaf'


class NodeClock:
    """A node's clock (``now_ns()``, integer ns) read cheaply: while ROS time is not active,
    rcl's ROS clock is the system clock (CLOCK_REALTIME), read here directly; ``Clock.now()``
    costs microseconds and the nodes read the clock at every message. Follows
    ``use_sim_time`` (rclpy's TimeSource switches the clock in its set callback)."""

    def __init__(self, node):
        self._node = node
        self._ros_time = node.get_clock().ros_time_is_active
        node.add_post_set_parameters_callback(self._on_parameters)

    def _on_parameters(self, parameters):
        if any(p.name == 'use_sim_time' for p in parameters):
            self._ros_time = self._node.get_clock().ros_time_is_active

    def now_ns(self):
        """The node clock now (ns; /clock under use_sim_time)."""
        if self._ros_time:
            return self._node.get_clock().now().nanoseconds
        return time.time_ns()


def apply_actions(node, actions, publish):
    """Carry out what a loop returned, in order: ``publish(output)`` for each output, the
    node's log for each :class:`~tyre_soil_ros.loop.actions.Event`."""
    log = node.get_logger()
    for action in actions:
        if not isinstance(action, Event):
            publish(action)
        elif action.level == 'warning':   # one call site per severity (rclpy's rule)
            log.warning(action.text)
        else:
            log.info(action.text)


def spin(node, kind, stop=()):
    """Spin ``node`` until ``stop`` is non-empty or its context is shut down."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=node.context)
        never = Future()

        def spin_a_while():
            # Every event of the next 0.1 s, dispatched in C++ (returns early at shutdown).
            executor.spin_until_future_complete(never, timeout_sec=0.1)
    else:
        executor = SingleThreadedExecutor(context=node.context)

        def spin_a_while():
            executor.spin_once(timeout_sec=0.1)
    executor.add_node(node)
    # The context's shutdown is noted by its own callback, not asked after every event:
    # Context.ok() takes a lock and costs microseconds, at 4 000 events/s a few % of a core.
    # (The callback returns None: rclpy calls a plain function as if a weak reference.)
    done = []
    node.context.on_shutdown(lambda: done.append(True))
    try:
        while not stop and not done and node.context.ok():
            while not stop and not done:
                spin_a_while()
    finally:
        executor.shutdown()


def watch_deafness(node, stop):
    """On a node that declares ``deaf_exit_s``: a steady timer that checks its subscriptions
    (:class:`~tyre_soil_ros.loop.deafness.DeafWatch`: matched publishers the ROS graph does
    not list) and, when the node is deaf, logs why and appends :data:`DEAF` to ``stop``; the
    spin then ends and :func:`run` returns :data:`EXIT_DEAF`. Returns the timer (or None)."""
    if not node.has_parameter(DEAF_PARAM):
        return None
    watch = DeafWatch(node.get_parameter(DEAF_PARAM).value)

    def on_parameters(parameters):
        for p in parameters:
            if p.name == DEAF_PARAM:
                watch.after_s = float(p.value)

    def check():
        topics = {}
        for sub in node.subscriptions:
            name = sub.topic_name
            matched = topics.get(name, (0, 0))[0]
            topics[name] = (max(matched, sub.get_publisher_count()),
                            node.count_publishers(name))
        why = watch.check(time.monotonic(), topics)
        if why and DEAF not in stop:
            node.get_logger().error(f'{why}; exiting with {EXIT_DEAF} for the supervisor to '
                                    'start it again')
            stop.append(DEAF)

    node.add_post_set_parameters_callback(on_parameters)
    return node.create_timer(DEAF_CHECK_PERIOD_S, check,
                             clock=Clock(clock_type=ClockType.STEADY_TIME))


def freeze_heap():
    """Move every object the garbage collector tracks so far (the imports' and the node's:
    numpy, scipy, rclpy, the filter) into its permanent generation (``gc.freeze()``), so
    that the collections while spinning traverse only what was made since. Without it a
    full (generation 2) collection of that heap stopped the simulator for 26 ms in a 12 s
    run of the default loop, with it no full collection ran (doc/simulator.md, "Latency").
    Objects made at start-up are then never collected (a cycle left by the imports stays
    allocated: start-up garbage only)."""
    gc.freeze()


def set_fifo(priority):
    """Put every thread of this process under SCHED_FIFO at ``priority`` (1-98), the ones
    it starts later inheriting it from theirs. Returns (threads set, None), or (0, the
    reason) if the system refuses, every thread then left as it was (normal scheduling).
    Linux: the threads are /proc/self/task."""
    param = os.sched_param(priority)
    done = []
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:
            continue                    # a thread that ended meanwhile
        except OSError as exc:
            set_normal(done)
            return 0, f'{type(exc).__name__}: {exc.strerror or exc}'
        done.append(tid)
    return len(done), None


def set_normal(tids=None):
    """Put threads of this process (``tids``; None: every one) back under normal
    scheduling (SCHED_OTHER): lowering one's own priority is always allowed."""
    for tid in _threads() if tids is None else tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass                        # a thread that ended meanwhile


def _threads():
    """The thread ids of this process (Linux: /proc/self/task)."""
    return sorted(int(t) for t in os.listdir('/proc/self/task'))


def apply_realtime_priority(node):
    """The node's ``realtime_priority`` parameter (if it declares one; 0: nothing) as the
    SCHED_FIFO priority of every thread of its process (:func:`set_fifo`), logged: INFO
    when set, WARNING when refused (the node runs on at normal priority). Returns the
    priority in effect (0: normal scheduling)."""
    if not node.has_parameter('realtime_priority'):
        return 0
    priority = int(node.get_parameter('realtime_priority').value)
    if priority <= 0:
        return 0
    count, error = set_fifo(priority)
    if error is not None:
        node.get_logger().warning(
            f'realtime_priority {priority} refused ({error}): SCHED_FIFO needs CAP_SYS_NICE '
            f'or an rtprio limit (ulimit -r) of at least {priority}; running at normal '
            'priority')
        return 0
    node.get_logger().info(f'realtime_priority: SCHED_FIFO {priority} on the {count} '
                           'threads of this process')
    return priority


def process_age_s():
    """Seconds since this process started (Linux: /proc/self/stat; None elsewhere)."""
    try:
        with open('/proc/self/stat', encoding='ascii') as stream:
            ticks = int(stream.read().rsplit(')', 1)[1].split()[19])
        return time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def _mark():
    return time.monotonic(), time.process_time()


#: The parts of a start-up, by the mark that ends each (in the order they happen).
PARTS = {'initialised': 'rclpy.init', 'imported': 'imports', 'built': 'construction'}


def startup_line(marks):
    """The log line of a node's start-up: wall (and CPU) seconds of each part, from
    ``marks`` {mark: (monotonic s, process CPU s)}: 'entered' (the entry point's first line),
    then 'initialised' (rclpy.init and the DDS participant), 'imported' (the node's module)
    and 'built' (its constructor), the first two in either order. bench/bench_startup.py reads
    it from restarted nodes' logs."""
    built = marks['built']
    age = process_age_s()
    parts = [f'started {age:.2f} s ago' if age is not None else 'started']
    if age is not None and 'entered' in marks:
        parts.append(f'interpreter {age - (built[0] - marks["entered"][0]):.2f} s')
    order = sorted(marks.items(), key=lambda item: item[1][0])
    for (_, begin), (end, at) in zip(order, order[1:]):
        wall, cpu = at[0] - begin[0], at[1] - begin[1]
        parts.append(f'{PARTS[end]} {wall:.2f} s ({cpu:.2f} s CPU)')
    return 'start-up: ' + ', '.join(parts)


class Start:
    """A node process's start before its node module is imported (:mod:`.entry`):
    ``rclpy.init`` and the context's DDS participant, made with a hidden placeholder node
    (``_<name>_start``: no parameter services, no rosout, no command-line arguments) that
    lives until the node is built.

    The participant's discovery by the others then runs (in DDS threads) while the node's
    imports run: a participant made only with the node was found by a running loop up to
    3 s later (its first announcements missed; the next ones are seconds apart), after the
    imports, where now it is found during them (bench/bench_startup.py, doc/robustness.md).
    The node itself is then one more node of an already discovered participant: its
    endpoints are matched at once."""

    def __init__(self, name, args=None, entered=()):
        self.marks = {'entered': entered[0]} if entered else {}
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        self.placeholder = rclpy.create_node(
            f'_{name}_start', use_global_arguments=False, start_parameter_services=False,
            enable_rosout=False)
        self.marks['initialised'] = _mark()

    def release(self):
        """The node is built (or its start failed): the placeholder goes."""
        if self.placeholder is not None:
            self.placeholder.destroy_node()
            self.placeholder = None


def run(node_class, name, args=None, fatal=(ValueError,), stop=None, start=None):
    """Entry point of ``ros2 run tyre_soil_ros <name>``; returns the exit status.

    A configuration error (``fatal``, raised while the node is built) is logged as FATAL
    with its message and gives exit status 1; a node that hears none of its peers
    (:func:`watch_deafness`) exits with 75. SIGINT and SIGTERM give 0 however many arrive
    and whenever: ``stop`` is the list the entry point's handlers have been filling since
    the process started (:mod:`tyre_soil_ros.entry`); a signal noted before the node is
    built ends the run before it spins, and once the run is over both signals are ignored,
    so a second Ctrl-C (``ros2 launch`` forwards one while the terminal sends its own) cannot
    land in the interpreter's shutdown and end the process with -2.

    ``start``: the :class:`Start` made before the node's module was imported (else rclpy is
    initialised here). Once the node is built, the time of each part of its start-up is
    logged (:func:`startup_line`).
    """
    stop = [] if stop is None else stop
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _frame: stop.append(number))
    try:
        return _run(node_class, name, args, fatal, stop, start)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


def _run(node_class, name, args, fatal, stop, start):
    if start is None:
        marks = {'imported': _mark()}
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        marks['initialised'] = _mark()
    else:
        marks = dict(start.marks, imported=_mark())
    node = None
    code = 0
    try:
        if stop:
            return 0                      # stopped while starting up
        node = node_class()
        marks['built'] = _mark()
        if start is not None:
            start.release()
        node.get_logger().info(startup_line(marks))
        freeze_heap()
        apply_realtime_priority(node)
        kind = (node.get_parameter('executor').value if node.has_parameter('executor')
                else 'events')
        watch_deafness(node, stop)
        spin(node, kind, stop)
        if DEAF in stop:
            code = EXIT_DEAF
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - decided below
        if node is not None and not node.context.ok():
            # SIGINT shut the context down while a callback was publishing (rclpy raises
            # RCLError "publisher's context is invalid"): a normal shutdown.
            pass
        elif node is None and isinstance(exc, fatal):
            # Invalid configuration at start-up: the message names parameter, file, profile.
            rclpy.logging.get_logger(name).fatal(str(exc))
            code = 1
        else:
            raise
    finally:
        if start is not None:
            start.release()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
