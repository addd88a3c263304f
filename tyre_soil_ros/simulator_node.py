"""The simulator node: the three-mass wheel-soil plant as a hardware stand-in on topics.

The logic (plant, load, commands and watchdog, clock lock, sensor rates and noise, scripted
terrain, runtime changes, diagnostics values) is the ROS-free
:class:`~tyre_soil_ros.loop.simulator.SimulatorLoop`. The node declares the parameters, turns
command messages into values and the loop's samples into messages on the topics of
:mod:`tyre_soil_ros.interfaces` (tables in ``doc/simulator.md``). A steady-clock timer
(``update_period_s``) advances the loop by the steps the wall clock calls for; with
``publish_clock: true`` the simulated time goes out on ``/clock`` and stamps everything, else
stamps come from the node clock. Tests call :meth:`SimulatorNode.advance` (``paused: true``).
"""

import ctypes
import time

# (OPENBLAS_NUM_THREADS=1 is set by the package's __init__, before numpy loads.)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from . import conversions as conv
from . import interfaces as itf
from . import node_main
from .loop.simulator import SimulatorLoop
from .ros_params import ParameterSet
from .schemas.simulator import SCHEMA

#: prctl(2) option PR_SET_TIMERSLACK (linux/prctl.h) and the slack the node asks for (ns).
PR_SET_TIMERSLACK = 29
TIMER_SLACK_NS = 1000


def set_timer_slack(slack_ns=TIMER_SLACK_NS):
    """Set this thread's timer slack (Linux; the default is 50 us, prctl(2)): the wait for a
    sample's due time (SimulatorNode.advance) then wakes within microseconds of it, not up
    to 50 us after it. True if set; elsewhere nothing happens."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0,
                                                       0) == 0
    except (OSError, AttributeError):
        return False


#: Command topics: channel name -> (topic, message reader).
COMMANDS = {'force': (itf.FORCE_COMMAND, conv.read_force),
            'pressure': (itf.PRESSURE_COMMAND, conv.read_pressure)}


class SimulatorNode(Node):
    """Node ``simulator``: steps the plant, publishes sensors/truth/clock, obeys commands."""

    def __init__(self, clock_topic=True, **kwargs):
        """``clock_topic`` False: with ``publish_clock`` the samples are still stamped with
        the simulated time, but /clock is left to the host (the vehicle simulator publishes
        the one /clock of all its wheels)."""
        super().__init__('simulator', **kwargs)
        self.params = ParameterSet(self, SCHEMA, bind=False)
        v = self.params.values
        self.loop = SimulatorLoop(v, time.monotonic(), self._set_soil_profile)
        self.params.bind(self.loop.validate, self._on_change)
        frame = v['frame_id']

        self._pub = {key: itf.publisher(self, topic) for key, topic in (
            ('wheel', itf.WHEEL_SENSOR), ('deflection', itf.DEFLECTION_SENSOR),
            ('load', itf.LOAD_SENSOR), ('pressure', itf.PRESSURE_SENSOR),
            ('actuator_force', itf.ACTUATOR_FORCE_SENSOR), ('truth_state', itf.TRUTH_STATE),
            ('truth_sinkage', itf.TRUTH_SINKAGE), ('truth_deflection', itf.TRUTH_DEFLECTION),
            ('truth_stiffness', itf.TRUTH_STIFFNESS), ('truth_pressure', itf.TRUTH_PRESSURE),
            ('truth_contact', itf.TRUTH_CONTACT), ('speed', itf.SPEED_SENSOR),
            ('diagnostics', itf.DIAGNOSTICS))}
        self._clock_topic = self.loop.clock_mode and clock_topic
        if self._clock_topic:
            self._pub['clock'] = itf.publisher(self, itf.CLOCK)
            self._clock_msg = itf.CLOCK.type()
        # The samples go out serialized (raw): each topic's bytes refilled per sample
        # (conversions.CdrPacker), half the cost of a built message's publication.
        stamp = conv.ns_to_stamp(0)
        joints = {'wheel': ['wheel'], 'deflection': ['tyre_deflection'],
                  'truth_state': itf.MASS_NAMES}
        msgs = {key: conv.make_joint_state(stamp, names, [0.0] * len(names),
                                           [0.0] * len(names))
                for key, names in joints.items()}
        for key in ('load', 'actuator_force'):
            msgs[key] = conv.make_force(stamp, frame, 0.0)
        for key in ('pressure', 'truth_pressure'):
            msgs[key] = conv.make_pressure(stamp, frame, 0.0)
        for key in ('truth_sinkage', 'truth_deflection', 'truth_stiffness', 'truth_contact'):
            msgs[key] = conv.make_scalar(stamp, frame, 0.0)
        msgs['speed'] = conv.make_speed(stamp, frame, 0.0)
        for msg in msgs.values():
            msg.header.frame_id = frame
        slots = dict.fromkeys(('wheel', 'deflection'), ('position', 'velocity'))
        slots.update(dict.fromkeys(('load', 'actuator_force'), ('wrench.force.z',)))
        slots.update(pressure=('fluid_pressure', 'variance'),
                     truth_state=('position', 'velocity', 'effort'),
                     truth_pressure=('fluid_pressure',), truth_contact=('vector.x', 'vector.z'),
                     speed=('twist.linear.x',))
        slots.update(dict.fromkeys(('truth_sinkage', 'truth_deflection', 'truth_stiffness'),
                                   ('vector.x',)))
        #: stream or truth topic -> (publisher, pack(stamp_ns, values)).
        self._out = {key: (self._pub[key], conv.CdrPacker(msgs[key], slots[key]).pack)
                     for key in msgs}
        self._write = {key: self._write_sample for key in (
            'wheel', 'deflection', 'load', 'actuator_force', 'pressure', 'speed')}
        self._write['truth'] = self._write_truth
        self._now_ns = node_main.NodeClock(self).now_ns
        set_timer_slack()            # the executor spins on this (the constructing) thread

        for kind, (topic, _) in COMMANDS.items():
            itf.subscription(self, topic, lambda msg, kind=kind: self._on_command(kind, msg))

        # Wall-clock timers (steady clock: they run even when use_sim_time is set).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(v['update_period_s'], self._on_timer, clock=steady)
        self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics, clock=steady)
        if v['terrain_sequence'] is None:
            # Declared as a string array without a default: give it an explicit empty value.
            self.set_parameters([Parameter('terrain_sequence', Parameter.Type.STRING_ARRAY, [])])
        self.get_logger().info(
            f'simulator: plant {v["plant"]}, soil {v["soil_profile"]}, tyre {v["tyre"]}, '
            f'actuation {v["actuation"]}, step {self.loop.dt * 1e3:g} ms, real-time factor '
            f'{v["real_time_factor"]:g}, clock {"published" if self.loop.clock_mode else "node"}')

    # -- parameters -----------------------------------------------------------------------
    def _on_change(self, changed):
        for line in self.loop.apply(changed):
            self.get_logger().info(line)

    def _set_soil_profile(self, profile):
        """A scripted terrain change, through the parameter (so it shows in param get)."""
        result = self.set_parameters([Parameter('soil_profile', value=profile)])[0]
        if result.successful:
            return None
        self.get_logger().error(f'scripted terrain change to {profile!r} failed: '
                                f'{result.reason}')
        return result.reason

    # -- time and commands ----------------------------------------------------------------
    def now_ns(self):
        """The time commands are judged against: simulated time with /clock, else node clock."""
        if self.loop.clock_mode:
            return self.loop.sim_time_ns
        return self._now_ns()

    def _on_command(self, kind, msg):
        """A command message: malformed ones are counted by reason, the rest validated."""
        channel = self.loop.channels[kind]
        try:
            value = COMMANDS[kind][1](msg)
        except conv.MessageError as exc:
            channel.reject(exc.reason, str(exc))
            return
        channel.offer(value, conv.stamp_to_ns(msg.header.stamp), self.now_ns())

    # -- stepping and publishing ----------------------------------------------------------
    def _on_timer(self):
        # The two clocks read together, the node clock first: a stamp (node clock) maps onto
        # the steady clock the wait for it runs on (advance), late by the time between the
        # two reads, never early.
        now_ns = self._now_ns()
        wall = time.monotonic()
        self.advance(self.loop.steps_due(wall), wall, now_ns)

    def advance(self, n, wall_s=None, now_ns=None):
        """Advance the plant by ``n`` internal steps, publishing every sample that falls due
        (and /clock after them); ``wall_s``: the timer tick's steady-clock time, ``now_ns``
        the node clock read with it (samples stamped when due on the wall-clock lock,
        SimulatorLoop.advance).

        A sample stamped after ``now_ns`` (the plant is stepped ``lead_s`` ahead, or a tick
        came a little early) is published when it falls due, never before: the node waits
        (sleeps) until the steady clock reaches ``wall_s`` + (stamp - ``now_ns``), at most
        ``lead_s`` plus a step. The samples of a stamp go out in the loop's order (wheel and
        deflection first: what the estimator waits for)."""
        if n <= 0:
            return
        if self.loop.clock_mode:
            now_ns = 0
        elif now_ns is None:
            now_ns = self._now_ns()
        write = self._write
        samples = self.loop.advance(n, now_ns, wall_s)
        due_ns = now_ns if wall_s is not None and not self.loop.clock_mode else None
        for stream, stamp_ns, value in samples:
            if due_ns is not None and stamp_ns > due_ns:
                self._wait_until(wall_s + (stamp_ns - now_ns) / 1e9)
                due_ns = stamp_ns
            write[stream](stream, stamp_ns, value)
            if stream == 'wheel' and due_ns is not None:
                # Its age when handed to DDS: steady clock now - when it fell due.
                self.loop.wheel_published(time.monotonic() - wall_s
                                          - (stamp_ns - now_ns) / 1e9)
        if self._clock_topic:
            self._clock_msg.clock = conv.ns_to_stamp(self.loop.sim_time_ns)
            self._pub['clock'].publish(self._clock_msg)

    def _wait_until(self, wall_s):
        """Sleep until the steady clock reads ``wall_s`` (bounded by the lead and a step of
        wall time: a guard, never reached on a steady clock)."""
        wait = wall_s - time.monotonic()
        if wait > 0.0:
            loop = self.loop
            time.sleep(min(wait, loop.lead_s + loop.dt / loop.values['real_time_factor']))
        self.loop.waited_s += max(wait, 0.0)

    def _write_sample(self, key, stamp_ns, value):
        """A sensor sample: wheel and deflection (position, velocity), load and actuator
        force (N), pressure (Pa, variance), speed (m/s: twist.linear.x, the rest 0)."""
        pub, pack = self._out[key]
        pub.publish(pack(stamp_ns, value if isinstance(value, tuple) else (value,)))

    def _write_truth(self, _, stamp_ns, truth):
        out = self._out
        for key, values in (
                ('truth_state', truth.position + truth.velocity + truth.effort),
                ('truth_sinkage', (truth.sinkage_m,)),
                ('truth_deflection', (truth.deflection_m,)),
                ('truth_stiffness', (truth.soil_stiffness_n_per_m,)),
                ('truth_pressure', (truth.pressure_pa,)),
                # x: contact force (N), z: 1 in contact, 0 airborne
                ('truth_contact', (truth.contact_force_n, 1.0 if truth.in_contact else 0.0))):
            pub, pack = out[key]
            pub.publish(pack(stamp_ns, values))

    # -- diagnostics ----------------------------------------------------------------------
    def diagnostic_status(self):
        """The node's DiagnosticStatus (level, message, key/values)."""
        publishers = {kind: self.count_publishers(topic.name)
                      for kind, (topic, _) in COMMANDS.items()}
        level, message, values = self.loop.status(time.monotonic(), publishers)
        values['parameter_rejections'] = self.params.rejections
        values['last_parameter_rejection'] = self.params.last_rejection
        return conv.make_status(f'{self.get_name()}: simulator',
                                self.get_fully_qualified_name(), level, message, values)

    def destroy_node(self):
        """Write the rest of the plant-rate truth log (``truth_log_file``), then destroy."""
        self.loop.flush_truth_log()
        return super().destroy_node()

    def publish_diagnostics(self):
        """Publish /diagnostics (called by the ~1 Hz wall timer); write the plant-rate truth
        log's new rows (``truth_log_file``)."""
        self.loop.flush_truth_log()
        status = self.diagnostic_status()
        stamp = conv.ns_to_stamp(self.now_ns())
        self._pub['diagnostics'].publish(conv.make_diagnostics(stamp, [status]))
        return status


def main(args=None):
    """Entry point of ``ros2 run tyre_soil_ros simulator``."""
    return node_main.run(SimulatorNode, 'simulator', args)


if __name__ == '__main__':
    raise SystemExit(main())
