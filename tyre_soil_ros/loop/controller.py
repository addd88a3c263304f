"""The controller's loop logic, ROS-free: estimates in, force and pressure commands out.

:class:`ControllerLoop` holds everything of the ``controller`` node that is not ROS: the
:class:`~tyre_soil_ros.core.pid.SinkageController`, the pairing of the two estimate topics,
the safe state, the watchdog rule, the known-load and known-pressure inputs, the actuator
check and the diagnostics values. Every call takes stamps and clock readings in integer ns
(one clock: the node clock, sim time with ``use_sim_time``) and plain values, and returns a
list of actions: :class:`Output` (a command to publish on ``command/actuator_force``,
``command/tyre_pressure`` and ``controller/state``) and :class:`Event` (a line to log).
Messages are parsed and their stamps checked by the node (:mod:`tyre_soil_ros.conversions`);
a message that fails goes to :meth:`ControllerLoop.rejected` with its reason.

Pairing: the loop runs on estimate arrival. When the estimate just received and one of the
last :data:`PAIR_BUFFER` of the other topic carry the same stamp (within
``stamp_tolerance_s``; the two topics' messages may be processed interleaved) and that stamp
is newer than the last one answered, one PID step is taken with dt = the stamp difference
(the watchdog period for the first step or after a gap longer than ``estimate_timeout_s``).
In ``target`` mode only the sinkage estimate is needed.

Freshness: the node refuses an estimate stamped more than ``max_estimate_age_s`` before its
clock (``stale_stamp``; :func:`~tyre_soil_ros.schemas.controller.max_estimate_age_s`, by
actuation: the latency the loop may answer). The liveness of the estimates is judged on their
arrival: an estimate stream whose latency grew (a lagging sensor link the estimator re-runs
from its history, its estimates still valid) keeps the loop closed, one that stops does not.

Safe state: no valid estimate answered for ``estimate_timeout_s`` of the node clock
(:meth:`ControllerLoop.watchdog`), an estimate
flagged invalid, non-finite or out of range, or no estimate yet at start-up -> zero force and
the last valid pressure, stamped with the clock at each watchdog tick; on the next valid pair
the controller resumes bumplessly (:meth:`SinkageController.resume`). It leaves the safe
state only once the command topic of the actuation has a matched subscriber (the plant;
``plant_listening``): a command published before discovery matched the plant never arrives
(reason ``no_plant``). No pressure command is output until the tyre's pressure is known
(measured before the first valid estimate, or a valid estimate answered); with pressure
actuation the loop does not close before it is measured (``pressure_unknown``).

Actuator check (force actuation, ``actuator_check``): the measured applied force is compared
with the commands output (:class:`~tyre_soil_ros.core.actuator.ActuatorCheck`); while the
plant is not following, the force is confined to the applied force +- half the tolerance.
"""

from collections import deque
from dataclasses import dataclass
from typing import List

from ..core.actuator import ActuatorCheck
from ..core.errors import ParameterError
from ..core.pid import SinkageController
from ..schemas.controller import build_config, max_estimate_age_s
from .actions import Event, Status  # noqa: F401 - part of this module's interface

NS = 1_000_000_000
#: Estimates kept per topic for pairing (8 at 200 Hz: 40 ms of interleaving).
PAIR_BUFFER = 8
#: Estimate topics, the keys of :meth:`ControllerLoop.estimate`.
ESTIMATES = ('sinkage', 'deflection')

#: Reasons an estimate is rejected or puts the node in its safe state (diagnostic counters).
REASONS = ('non_finite', 'negative_sigma', 'zero_stamp', 'future_stamp', 'stale_stamp',
           'flagged_invalid', 'out_of_range', 'stamp_not_increasing', 'load_non_finite',
           'load_out_of_range', 'pressure_unknown', 'pressure_non_finite',
           'pressure_out_of_range', 'pressure_zero_stamp', 'pressure_future_stamp',
           'pressure_stale_stamp', 'no_plant', 'actuator_force_non_finite',
           'actuator_force_zero_stamp', 'actuator_force_future_stamp',
           'actuator_force_stale_stamp', 'actuator_force_out_of_range',
           'actuator_force_out_of_order')
#: Prefix of a message's rejection reason per input (an estimate's has none).
PREFIXES = {'estimate': '', 'load': 'load_', 'pressure': 'pressure_',
            'actuator_force': 'actuator_force_'}
#: Estimate faults that also put the loop in its safe state.
SAFE_FAULTS = ('non_finite', 'negative_sigma')


@dataclass
class Output:
    """A command to publish, stamped ``stamp_ns``: force (N) and pressure setpoint (kPa; only
    published when ``publish_pressure``), and the ``controller/state`` positions in the order
    of ``interfaces.CONTROLLER_STATE_NAMES`` (error m, P/I/D/FF/output N, pressure Pa, flags)."""

    stamp_ns: int
    frame: str
    force_n: float
    pressure_kpa: float
    publish_pressure: bool
    state_values: List[float]


def validate(values):
    """None, or the reason the parameter values cannot build a controller (cross-checks)."""
    try:
        build_config(values)
    except ParameterError as exc:
        return str(exc)
    return None


def _always_listening(_actuation):
    return True


class ControllerLoop:
    """The controller's state and rules; see the module docstring.

    ``values`` are the parameter values (:data:`tyre_soil_ros.schemas.controller.SCHEMA`);
    ``plant_listening(actuation)`` says whether the command topic of ``actuation`` ('force'
    or 'pressure') has a matched subscriber.
    """

    def __init__(self, values, plant_listening=_always_listening):
        self.values = dict(values)
        v = self.values
        self.plant_listening = plant_listening
        self.ctrl = SinkageController(build_config(v))
        self.actuator = ActuatorCheck(v['actuator_tolerance_n'], v['actuator_window_s'],
                                      v['load_timeout_s'])
        self._apply_manual()
        self.rejections = {reason: 0 for reason in REASONS}
        self.last_rejection = ''
        self.safe = True
        self.safe_reason = 'no_estimate'
        self.safe_entries = 0
        self.updates = 0
        # Age (clock minus stamp) of the estimates answered: the loop latency so far.
        self.estimate_age_ns = None           # of the last one
        self.estimate_age_max_ns = None       # largest since new_latency_window()
        # The last few estimates per topic, (stamp_ns, value, frame): a deflection estimate
        # processed after the next sinkage estimate still finds its partner.
        self.estimates = {key: deque(maxlen=PAIR_BUFFER) for key in ESTIMATES}
        self._answered_ns = None            # stamp of the last estimate answered
        self._answered_at_ns = None         # its arrival (node clock): the liveness
        self._last_valid_ns = None
        self.load_n = float(v['nominal_load_n'])
        self._load_ns = None
        self.last_force = 0.0
        self.last_pressure_kpa = self.ctrl.pressure.value
        # No pressure command until the tyre's pressure is known (measured, or a valid
        # estimate answered): a blind nominal setpoint would be a jump.
        self.pressure_known = False

    # -- parameters -----------------------------------------------------------------------
    def configure(self, values, changed=()):
        """Accepted parameter ``values`` (all of them); ``changed``: the names changed."""
        self.values = dict(values)
        v = self.values
        self.ctrl.set_config(build_config(v))
        self._apply_manual()
        self.actuator.configure(v['actuator_tolerance_n'], v['actuator_window_s'],
                                v['load_timeout_s'])
        if 'actuation' in changed or 'actuator_check' in changed:
            self.actuator.reset()

    def _apply_manual(self):
        if self.values['automatic']:
            self.ctrl.pid.set_automatic()
        else:
            self.ctrl.pid.set_manual(self.values['manual_force_n'])

    def max_age_ns(self, source):
        """Oldest stamp (ns, against the node clock) accepted from ``source`` ('estimate',
        'pressure', 'actuator_force')."""
        if source == 'estimate':
            return int(max_estimate_age_s(self.values) * NS)
        return int(self.values['load_timeout_s'] * NS)

    @property
    def checking(self):
        """True when the actuator check is on (force actuation and ``actuator_check``)."""
        return self.values['actuator_check'] and self.values['actuation'] == 'force'

    @property
    def wants_pressure(self):
        """True while the measured tyre pressure is still adopted (no valid estimate yet)."""
        return self._last_valid_ns is None

    # -- inputs ---------------------------------------------------------------------------
    def _reject(self, reason, text):
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        self.last_rejection = f'{reason}: {text}'

    def rejected(self, source, reason, text, now_ns):
        """A message of ``source`` (a key of :data:`PREFIXES`) failed parsing or its stamp
        check with ``reason`` (``conversions.MessageError.reason``); returns the actions."""
        if source == 'pressure' and not self.wants_pressure:
            return []
        self._reject(PREFIXES[source] + reason, text)
        if source == 'estimate' and reason in SAFE_FAULTS:
            return self.enter_safe(reason, now_ns)
        return []

    def pressure(self, pressure_kpa):
        """Measured tyre pressure (kPa): the held pressure before any valid estimate."""
        if not self.wants_pressure:
            return []
        if not 0.0 < pressure_kpa < 2000.0:
            self._reject('pressure_out_of_range', f'tyre pressure {pressure_kpa:g} kPa')
            return []
        held = self.ctrl.config.mapping.ctis.clamp(pressure_kpa)
        self.ctrl.pressure.value = held
        self.last_pressure_kpa = held
        self.pressure_known = True
        return []

    def load(self, load_n, now_ns):
        """sensors/load: the known wheel load (N), received at ``now_ns``."""
        if not 0.0 <= load_n <= self.values['max_load_n']:
            self._reject('load_out_of_range', f'load {load_n:g} N outside [0, max_load_n]')
            return []
        self.load_n = load_n
        self._load_ns = now_ns
        return []

    def load_stale(self, now_ns):
        """True when no load arrived within ``load_timeout_s`` (the last one is used)."""
        return (self._load_ns is None
                or now_ns - self._load_ns > self.values['load_timeout_s'] * NS)

    def actuator_force(self, stamp_ns, force_n, now_ns):
        """sensors/actuator_force: the force (N) the plant applied over the step ending at
        ``stamp_ns``, received at ``now_ns``; returns the following/not-following events."""
        v = self.values
        if not abs(force_n) <= v['max_load_n']:
            self._reject('actuator_force_out_of_range', f'measured actuator force '
                         f'{force_n:g} N beyond max_load_n')
            return []
        if self.actuator.measured_ns is not None and stamp_ns < self.actuator.measured_ns:
            self._reject('actuator_force_out_of_order', 'measured actuator force stamped '
                         'before the previous one')
            return []
        if not (self.actuator.measured(stamp_ns, force_n, now_ns) and self.checking):
            return []
        if self.actuator.following:
            return [Event('info', f'the plant follows the force commands again '
                                  f'(applied {force_n:.0f} N)')]
        return [Event('warning', f'the plant is not following the force commands: applied '
                                 f'{force_n:.0f} N, {self.actuator.offset_n:.0f} N off the '
                                 f'commands of the last {v["actuator_window_s"]:g} s; force '
                                 f'confined to +-{v["actuator_tolerance_n"] / 2:g} N around it')]

    def estimate(self, key, stamp_ns, value, valid, frame, now_ns):
        """estimate/<key> (value m, validity flag, header frame) stamped ``stamp_ns`` arrived
        at ``now_ns``: validate, pair, maybe take a PID step; returns the actions."""
        if not valid:
            self._reject('flagged_invalid', f'{key} estimate flagged invalid by its producer')
            return self.enter_safe('flagged_invalid', now_ns)
        if not abs(value) <= self.values['max_sinkage_m']:
            self._reject('out_of_range', f'{key} estimate {value:g} m beyond max_sinkage_m')
            return self.enter_safe('out_of_range', now_ns)
        self.estimates[key].append((stamp_ns, value, frame))
        return self._try_update(key, now_ns)

    def _pair(self, key, tolerance_ns):
        """(sinkage, deflection): the estimate of ``key`` just received and the newest one
        of the other topic stamped within the tolerance of it, or None."""
        other = 'deflection' if key == 'sinkage' else 'sinkage'
        new = self.estimates[key][-1]
        for candidate in reversed(self.estimates[other]):
            if abs(candidate[0] - new[0]) <= tolerance_ns:
                return (new, candidate) if key == 'sinkage' else (candidate, new)
        return None

    def _try_update(self, key, now_ns):
        v = self.values
        if v['mode'] == 'deflection':
            pair = self._pair(key, v['stamp_tolerance_s'] * NS)
            if pair is None:
                return []
            s, d = pair
            stamp_ns = max(s[0], d[0])
            deflection = d[1]
        else:
            if not self.estimates['sinkage']:
                return []
            s = self.estimates['sinkage'][-1]
            d = self.estimates['deflection'][-1] if self.estimates['deflection'] else None
            stamp_ns = s[0]
            deflection = d[1] if d is not None else 0.0
        if self._answered_ns is not None and stamp_ns <= self._answered_ns:
            if stamp_ns < self._answered_ns:
                self._reject('stamp_not_increasing', 'estimate stamp older than the last one '
                             'answered')
            return []
        if not self.pressure_known:
            if v['actuation'] == 'pressure':
                # The setpoint must continue from the tyre's pressure: stay safe until
                # sensors/tyre_pressure has said what it is.
                self._reject('pressure_unknown', 'no tyre pressure measured yet')
                return []
            self.pressure_known = True
        if self.safe and not self.plant_listening(v['actuation']):
            self._reject('no_plant', f'no subscriber matched on the {v["actuation"]} command '
                         'topic yet')
            self.safe_reason = 'no_plant'
            return []
        if self._answered_ns is None or \
                stamp_ns - self._answered_ns > v['estimate_timeout_s'] * NS:
            dt = v['watchdog_period_s']   # first step (or after a gap): no history to use
        else:
            dt = (stamp_ns - self._answered_ns) / NS
        self._answered_ns = stamp_ns
        self._answered_at_ns = now_ns
        self._last_valid_ns = stamp_ns
        self.estimate_age_ns = max(now_ns - stamp_ns, 0)
        self.estimate_age_max_ns = max(self.estimate_age_max_ns or 0, self.estimate_age_ns)
        actions = []
        if self.safe:
            self.ctrl.resume(self.load_n)
            self.safe = False
            actions.append(Event('info', f'valid estimates: leaving the safe state '
                                         f'({self.safe_reason})'))
            self.safe_reason = ''
            self._apply_manual()
        limits = self.actuator.limits(now_ns) if self.checking else None
        cmd = self.ctrl.update(s[1], deflection, self.load_n, dt,
                               feedforward=v['feedforward_n'], limits=limits)
        self.updates += 1
        actions.append(self._output(stamp_ns, s[2] or v['frame_id'], cmd.force_n,
                                    cmd.pressure_kpa, now_ns))
        return actions

    # -- safe state -----------------------------------------------------------------------
    def enter_safe(self, reason, now_ns):
        """Zero force, hold the last valid pressure, report ``reason``; returns the actions
        (the hold stamped ``now_ns``)."""
        actions = []
        if not self.safe:
            self.safe_entries += 1
            actions.append(Event('warning', f'safe state: {reason} (zero force, pressure held '
                                            f'at {self.ctrl.pressure.value:.1f} kPa)'))
        self.safe = True
        self.safe_reason = reason
        self.ctrl.hold()
        for history in self.estimates.values():
            history.clear()
        actions.append(self._hold(now_ns))
        return actions

    def _hold(self, now_ns):
        return self._output(now_ns, self.values['frame_id'], 0.0, self.ctrl.pressure.value,
                            now_ns)

    def watchdog(self, now_ns):
        """The staleness check at ``now_ns``: safe state if no valid estimate was answered
        (arrived) within ``estimate_timeout_s``; while safe, the hold again (the plant's
        command watchdog keeps it)."""
        if not self.safe and (self._answered_at_ns is None or now_ns - self._answered_at_ns
                              > self.values['estimate_timeout_s'] * NS):
            return self.enter_safe('stale_estimate', now_ns)
        if self.safe:
            return [self._hold(now_ns)]
        return []

    # -- outputs --------------------------------------------------------------------------
    def _output(self, stamp_ns, frame, force_n, pressure_kpa, now_ns):
        """The command (recorded for the actuator check as output at ``now_ns``)."""
        self.last_force = float(force_n)
        self.last_pressure_kpa = float(pressure_kpa)
        self.actuator.commanded(now_ns, self.last_force)
        t = self.ctrl.pid.terms
        safe = self.safe
        state = [t.error, 0.0 if safe else t.p, 0.0 if safe else t.i,
                 0.0 if safe else t.d, 0.0 if safe else t.feedforward, force_n,
                 pressure_kpa * 1e3, float(t.limited or t.rate_limited), float(safe),
                 float(self.ctrl.pid.automatic), float(self.ctrl.config.mode == 'target')]
        return Output(int(stamp_ns), frame, float(force_n), float(pressure_kpa),
                      self.pressure_known, state)

    def new_latency_window(self):
        """Start a new window of the largest estimate age (after each /diagnostics)."""
        self.estimate_age_max_ns = None

    def status(self, now_ns, parameter_rejections=0, last_parameter_rejection=''):
        """The :class:`Status` at ``now_ns`` (the node adds its parameter rejections)."""
        v = self.values
        problems = []
        if self.safe:
            problems.append(f'safe state ({self.safe_reason}): zero force, pressure held')
        load_stale = self.load_stale(now_ns)
        if load_stale:
            problems.append('load stale or missing: the pressure mapping uses '
                            f'{self.load_n:.0f} N')
        age_max = self.estimate_age_max_ns
        if v['actuation'] == 'force' and age_max is not None \
                and age_max > v['latency_warn_s'] * NS:
            problems.append(f'estimates answered up to {age_max / 1e6:.0f} ms after their '
                            f'measurement (latency_warn_s {v["latency_warn_s"] * 1e3:g} ms)')
        following = self.actuator.following if (
            self.checking and self.actuator.known(now_ns)) else None
        if following is False:
            problems.append(f'plant not following the force commands: applied '
                            f'{self.actuator.applied_n:.0f} N, force confined around it')
        t = self.ctrl.pid.terms
        values = {'safe_state': self.safe, 'safe_reason': self.safe_reason,
                  'safe_entries': self.safe_entries, 'updates': self.updates,
                  'mode': v['mode'], 'actuation': v['actuation'],
                  'automatic': self.ctrl.pid.automatic, 'kp': float(v['kp']),
                  'ki': float(v['ki']), 'kd': float(v['kd']), 'error_m': float(t.error),
                  'force_n': self.last_force, 'pressure_setpoint_kpa': self.last_pressure_kpa,
                  'load_n': self.load_n, 'load_stale': load_stale,
                  'output_limited': bool(t.limited or t.rate_limited),
                  'parameter_rejections': parameter_rejections,
                  'last_parameter_rejection': last_parameter_rejection,
                  'last_rejection': self.last_rejection,
                  'estimate_age_ms': None if self.estimate_age_ns is None
                  else self.estimate_age_ns / 1e6,
                  'estimate_age_max_ms': None if age_max is None else age_max / 1e6,
                  'actuator_following': 'unknown' if following is None else following,
                  'actuator_applied_n': self.actuator.applied_n,
                  'actuator_offset_n': self.actuator.offset_n,
                  'actuator_not_following': self.actuator.episodes}
        for reason, count in self.rejections.items():
            values[f'rejected_{reason}'] = count
        return Status('warn' if problems else 'ok',
                      '; '.join(problems) if problems else 'closed loop', values)
