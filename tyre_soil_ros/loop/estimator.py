"""The estimator node's loop logic, ROS-free: :class:`EstimatorFrontEnd` around the filter.

The front end takes what the node's subscriptions received as stamps (integer ns) and plain
values, and returns what the node publishes (:class:`Output`, :class:`Status`, log lines). The
filter is :class:`~tyre_soil_ros.core.estimator.SoilStiffnessEKF`; ``clock`` is the node clock
(a callable returning integer ns), so a test drives it by hand.

Time: the filter runs on measurement stamps. A wheel or deflection measurement stamped later
than the filter's time first predicts the filter to that stamp (with the load measured at or
before the start of the interval and the actuator force measured at or before it, or with
``force_input: command`` the latest fresh command, held over the interval), then updates; one
stamped at the filter's time only updates. One stamped earlier (out of sequence: a link whose
latency grew, sensors with different latencies) re-runs the filter from its stamp
(:mod:`~tyre_soil_ros.core.lag_history`: the filter's prior at each stamp of the last
``history_length_s`` and the measurements taken there); one older than that is rejected
(``older_than_history``). The estimates of a stamp are returned once every live position
sensor has reported it, and never for a stamp older than the last one returned. While both
position sensors are silent longer than ``sensor_timeout_s``, :meth:`EstimatorFrontEnd.watch`
forecasts on the node clock (predict-only on a copy of the filter, which stays at its last
measurement so the late measurements of a lagging link still fit in; estimates stamped with
the forecast time); they are flagged invalid once the silence exceeds ``invalid_after_s``.
Each measurement-based output carries its age (node clock minus stamp); a consumer sees it as
its clock minus the header stamp.

Bursts: :meth:`EstimatorFrontEnd.receive` takes every input message with the node clock's time
of its arrival and handles it at once when it may be needed now (the last position
measurement of a stamp, counting the queued ones, when that stamp or the next one is due for
publication; any before the filter is initialised), else queues it. The queue is handled in
arrival order, each message at its own arrival time, by the next message handled at once,
before a forecast, the diagnostics, a parameter change or a reset, and when it holds
``MAX_QUEUED`` messages. The outputs are the same numbers as handling each message on
arrival, given out by the same message (test/loop/test_estimator_loop.py compares them bit
for bit); only the work moves: on a 1 kHz stream with estimates at 200 Hz the filter runs
four stamps in one go and the due one in a second, where a wake-up for each measurement
found the caches cold (the same callbacks paced at 1 kHz cost about twice as much per stamp
as back to back: doc/estimator.md, "Keeping up").

Rejections are counted per input topic and reason (``rejections``; the reasons of the stamp
check are ``zero_stamp``, ``future_stamp``, ``stale_stamp``; then the message's own, e.g.
``non_finite``, ``wrong_names``; ``out_of_range``, ``out_of_order`` (the inputs),
``older_than_history`` (the position sensors), and the filter's ``gated``, ``impossible``).
"""

from collections import Counter, deque
from dataclasses import dataclass
from functools import partial
import math

from ..core.errors import ParameterError, ProfileError
from ..core.estimator import Estimate, SoilStiffnessEKF
from ..core import stamps
from ..core.history import StampedHistory
from ..core.lag_history import LagHistory
from ..schemas.estimator import (build_bekker, build_config, build_gating, build_noise,
                                 GATING_KEYS, INPUT_TOPICS, NOISE_KEYS, POSITION_SENSORS,
                                 PRIOR_KEYS)

NS = 1_000_000_000
#: Filter events worth a line in the log (they change the estimate's meaning).
LOGGED_EVENTS = ('model_change', 'stiffness_clamped', 'mass_scale_clamped', 'non_finite_state',
                 'state_out_of_range', 'covariance_not_pd')
#: Samples kept of each measured input (load, actuator force): 4 s at 1 kHz, more than the
#: longest history (a re-run looks the inputs up at past stamps).
INPUT_HISTORY = 4096
#: Share of the nominal load below which a lift-off is not looked for [assumption: a tenth;
#: the wheels of a vehicle at rest carry their share of its weight].
LIFT_OFF_MIN_LOAD = 0.1
#: Filter update results counted as rejections of the measurement's topic.
FILTER_REJECTIONS = ('gated', 'non_finite', 'impossible', 'wrong_length')
#: Messages queued at most before they are handled (EstimatorFrontEnd.receive): 16 stamps
#: of the four 1 kHz streams, a burst of 16 ms [assumption: a bound on the queue's age
#: well below sensor_timeout_s, 0.1 s; with the default 200 Hz estimates the queue holds
#: four stamps].
MAX_QUEUED = 64


def check_values(values, library):
    """The node's cross-parameter check of candidate values: None or the reason."""
    if values['sensor_timeout_s'] >= values['invalid_after_s']:
        return (f'sensor_timeout_s = {values["sensor_timeout_s"]:g} must be below '
                f'invalid_after_s = {values["invalid_after_s"]:g}')
    try:
        build_config(values, library)
    except (ParameterError, ProfileError) as exc:
        return str(exc)
    return None


def stamp_problem(t_ns, now_ns, max_age_ns, max_future_ns):
    """Why a message stamp is refused against the node clock (the reason key), or None
    (the rules of :func:`tyre_soil_ros.core.stamps.stamp_problem`)."""
    problem = stamps.stamp_problem(t_ns, now_ns, max_age_ns, max_future_ns)
    return problem[0] if problem else None


@dataclass(frozen=True)
class Output:
    """The estimates of one stamp as the node publishes them.

    ``valid`` flags sinkage and deflection, ``stiffness_valid`` the stiffness; the innovation
    fields hold the latest position innovation (m), velocity innovation (m/s) and NIS of each
    position sensor (wheel, deflection), 0 before the first update.
    """

    stamp_ns: int
    estimate: Estimate
    valid: bool
    stiffness_valid: bool
    innovation_position: tuple
    innovation_velocity: tuple
    nis: tuple
    age_ns: int = 0


@dataclass(frozen=True)
class Status:
    """The diagnostics of the estimator: level 'ok' or 'warn', message and values."""

    level: str
    message: str
    values: dict


class EstimatorFrontEnd:
    """Everything of the estimator node between its messages and the filter.

    ``values`` are the node's parameter values (schemas/estimator.py), ``library`` the soil
    profiles the nominal profile is looked up in, ``clock()`` the node clock (ns).
    """

    def __init__(self, values, library, clock):
        self.values = dict(values)
        self.library = library
        self._clock = clock
        self.filter = SoilStiffnessEKF(build_config(self.values, library))
        self.rejections = {topic: Counter() for topic in INPUT_TOPICS}
        self.received = Counter()
        self.published = 0
        self.resets = 0
        self.predict_only_steps = 0
        self.overruns = 0
        #: Durations of the last position callbacks (us).
        self.callback_us = deque(maxlen=2000)
        #: Filter time (ns): the stamp it has been predicted to; None until initialised.
        self.filter_time_ns = None
        #: sensor -> stamp of its last accepted measurement.
        self.reported = {}
        #: Low-passed measured tyre pressure (kPa) and the one the filter was last given.
        self.pressure_kpa = None
        self.applied_pressure_kpa = None
        #: Average period between position stamps (s); None before two.
        self.period_s = None
        self._pending = {}          # sensor -> (stamp_ns, z) before initialisation
        self._rx_ns = {}            # input -> node-clock time of its last accepted message
        self._loads = StampedHistory(INPUT_HISTORY)
        self._forces = {'measured': StampedHistory(INPUT_HISTORY),
                        'command': StampedHistory(maxlen=1)}
        #: Priors and measurements of the last history_length_s (re-runs from late stamps).
        self._history = LagHistory(int(self.values['history_length_s'] * NS))
        #: Late measurements taken by a re-run, and the prediction steps re-run for them.
        self.late_measurements = 0
        self.replayed_steps = 0
        #: Outputs not published because not yet due at publish_rate_hz.
        self.decimated = 0
        self.airborne_measurements = 0
        self._now = clock()         # the node clock at the message being handled
        #: Messages not yet handled: (topic, stamp_ns, value, error, arrival time), and the
        #: outputs and Bekker estimates of those handled but not yet returned.
        self._queue = []
        self._ready = []
        self._bekker_ready = []
        self._handled = 0           # position measurements handled since callback_done
        self._latest = {}           # position sensor -> newest stamp received (queued or not)
        self._handlers = {'wheel': partial(self._on_position_at, 'wheel'),
                          'deflection': partial(self._on_position_at, 'deflection'),
                          'load': self._on_load_at, 'pressure': self._on_pressure_at,
                          'actuator_force': partial(self._on_force_at, 'actuator_force'),
                          'force': partial(self._on_force_at, 'force')}
        self._stamp_limits()
        #: The steady-sinkage Bekker fit (core/bekker_online.py) and why samples were not
        #: taken; the filter's model changes and resets it has seen (a new soil).
        self.bekker = build_bekker(self.values, library)
        self.bekker_skipped = Counter()
        self._bekker_epoch = 0
        #: Stamp since which the wheel is airborne (None: the tyre carries load), and the
        #: lift-offs and touch-downs seen.
        self.airborne_ns = None
        self.lift_offs = self.touch_downs = 0
        self._settle_until_ns = None
        self._out_stamp = None      # stamp of the last measurement-based output
        self._forecast_ns = None    # time of the last predict-only forecast
        self._age_ns = None         # age of the last measurement-based output (ns)
        self._age_max_ns = 0        # the largest since the last status()
        self._pressure_stamp = None
        self._last_pos_stamp = None
        self._logged_events = {}
        # The latest update result (innovation, NIS) per sensor, None before the first; read
        # into the outputs only when one is published (_innovations).
        self._last_innovation = dict.fromkeys(POSITION_SENSORS)

    # -- parameters -----------------------------------------------------------------------
    def set(self, changed):
        """Apply accepted parameter changes; return a log line if the filter restarts.
        (The messages received before the change are handled first.)"""
        self._drain()
        self.values.update(changed)
        v = self.values
        if 'force_input' in changed and v['force_input'] != 'command':
            self._forces['command'].clear()
        if 'history_length_s' in changed:
            self._history.length_ns = int(v['history_length_s'] * NS)
        self._stamp_limits()
        if 'nominal_profile' in changed:
            self.filter = SoilStiffnessEKF(build_config(v, self.library))
            self.bekker = build_bekker(v, self.library)
            return self._restart('nominal_profile changed')
        if any(k in changed for k in NOISE_KEYS):
            self.filter.set_noise(build_noise(v))
        if any(k in changed for k in GATING_KEYS):
            self.filter.set_gating(build_gating(v))
        # The filter undoes the pressure low-pass it is given, so it follows its time constant.
        if any(k in changed for k in PRIOR_KEYS + ('pressure_time_constant_s',)):
            self.filter.set_config(build_config(v, self.library))
        return None

    def _stamp_limits(self):
        """The stamp check's limits in ns (max_stamp_age_s, max_future_s), once per change."""
        v = self.values
        self._max_age_ns = int(v['max_stamp_age_s'] * NS)
        self._max_future_ns = int(v['max_future_s'] * NS)
        # Read per measurement: the same products as v[...] * NS, once per change.
        self._sensor_timeout_ns = v['sensor_timeout_s'] * NS
        self._force_timeout_ns = v['force_timeout_s'] * NS

    # -- inputs ---------------------------------------------------------------------------
    def receive(self, topic, stamp_ns, value, error=None):
        """A message of the input ``topic`` (one of INPUT_TOPICS) stamped ``stamp_ns`` with
        its value (a position measurement's z, a force or load in N, a pressure in Pa; None
        and ``error`` its reason key when malformed), received now: handled at once or
        queued for the next burst (module doc). Returns the outputs to publish, oldest
        first (a list, often empty); :meth:`take_bekker` has the Bekker estimates."""
        queue = self._queue
        now = self._clock()
        queue.append((topic, stamp_ns, value, error, now))
        if topic in POSITION_SENSORS:
            latest = self._latest
            if latest.get(topic, stamp_ns) <= stamp_ns:
                latest[topic] = stamp_ns
            if not self._may_wait(topic, stamp_ns, now):
                return self.flush()
        if len(queue) >= MAX_QUEUED:
            return self.flush()
        return []

    def _may_wait(self, sensor, t, now):
        """A ``sensor`` measurement stamped t, received at ``now``, may wait for a burst:
        neither t nor the next stamp is due for publication (the rule of
        :meth:`_output_if_complete`), or one is but another live position sensor has not
        yet sent stamp t (the stamp's estimates come out of its last measurement, as when
        each is handled at once). Only when the work is done depends on it, not what."""
        period = self.period_s
        if period is None or self.filter_time_ns is None:
            return False
        rate = self.values['publish_rate_hz']
        if rate > 0.0 and self._out_stamp is not None and (
                t + period * NS - self._out_stamp < (1.0 / rate - 0.5 * period) * NS):
            return True
        timeout = self._sensor_timeout_ns
        for other in POSITION_SENSORS:
            if other != sensor and self._latest.get(other, t - 1) < t:
                rx = self._rx_ns.get(other)
                if rx is not None and now - rx <= timeout:
                    return True
        return False

    def flush(self):
        """Handle every queued message; return the outputs to publish (oldest first)."""
        self._drain()
        out, self._ready = self._ready, []
        return out

    def _drain(self):
        """Handle the queued messages in arrival order, each at its arrival time; keep
        their outputs and Bekker estimates for :meth:`flush` and :meth:`take_bekker`."""
        queue = self._queue
        if not queue:
            return
        self._queue = []
        handlers, ready, bekker = self._handlers, self._ready, self.bekker
        for topic, stamp_ns, value, error, now in queue:
            out = handlers[topic](stamp_ns, value, error, now)
            if out is not None:
                ready.append(out)
            if topic in POSITION_SENSORS:
                # Each new Bekker estimate as it was after its measurement.
                b = bekker.take()
                if b is not None:
                    self._bekker_ready.append(b)

    @property
    def queued(self):
        """The messages queued for the next burst."""
        return len(self._queue)

    def handled(self):
        """The position measurements handled (at once or in a burst) since the last call."""
        n, self._handled = self._handled, 0
        return n

    def _accept(self, topic, stamp_ns, error, now=None):
        """Count the message (received at node-clock time ``now``; None: now); False (and
        a rejection) for a bad stamp or a malformed message (``error``: its reason key)."""
        self.received[topic] += 1
        # One clock reading per message (the node clock costs microseconds a call).
        if now is None:
            now = self._clock()
        self._now = now
        if error is None and stamp_ns and stamp_ns - now <= self._max_future_ns and \
                now - stamp_ns <= self._max_age_ns:
            return True             # the common case of stamp_problem's rules, inline
        reason = stamp_problem(stamp_ns, now, self._max_age_ns, self._max_future_ns) or error
        if reason:
            self.rejections[topic][reason] += 1
            return False
        return True

    def on_load(self, stamp_ns, load_n, error=None, now=None):
        """A measured wheel load (N) stamped ``stamp_ns`` (received at ``now``: None, now).
        Handled at once, as are the other ``on_*`` (:meth:`receive` queues)."""
        self._drain()
        self._on_load_at(stamp_ns, load_n, error, now)

    def _on_load_at(self, stamp_ns, load_n, error, now):
        if not self._accept('load', stamp_ns, error, now):
            return
        if not -1e5 <= load_n <= 1e6:      # a noisy reading of a small load may be negative
            self.rejections['load']['out_of_range'] += 1
            return
        if not self._loads.append(stamp_ns, load_n):
            self.rejections['load']['out_of_order'] += 1
            return
        self._rx_ns['load'] = self._now

    def load_at(self, t_ns):
        """Latest measured load stamped at or before t (the oldest known if none; the
        nominal load without any)."""
        return self._loads.at(t_ns, self.values['nominal_load_n'])

    def on_force(self, topic, stamp_ns, force_n, error=None, now=None):
        """An actuator force (N): measured (topic ``'actuator_force'``) or the command
        (``'force'``)."""
        self._drain()
        self._on_force_at(topic, stamp_ns, force_n, error, now)

    def _on_force_at(self, topic, stamp_ns, force_n, error, now):
        if not self._accept(topic, stamp_ns, error, now):
            return
        if abs(force_n) > 1e6:
            self.rejections[topic]['out_of_range'] += 1
            return
        history = self._forces['measured' if topic == 'actuator_force' else 'command']
        if topic == 'force':
            history.clear()         # the latest command is what counts, whatever its stamp
        if not history.append(stamp_ns, force_n):
            self.rejections[topic]['out_of_order'] += 1
            return
        self._rx_ns[topic] = self._now

    def force_at(self, t_ns):
        """The actuator force held over a prediction from t: the one measured at or before
        t (force_input measured) or the latest command (command); 0 when older than
        force_timeout_s or with force_input none."""
        v = self.values
        if v['force_input'] == 'none':
            return 0.0
        history = self._forces[v['force_input']]
        age = history.age_ns(t_ns)
        if age is None or age > self._force_timeout_ns:
            return 0.0
        return history.at(t_ns)

    def on_pressure(self, stamp_ns, pressure_pa, error=None, now=None):
        """A measured tyre pressure (Pa): low-passed, then Kt, Ct follow it (0.5 kPa steps)."""
        self._drain()
        self._on_pressure_at(stamp_ns, pressure_pa, error, now)

    def _on_pressure_at(self, stamp_ns, pressure_pa, error, now):
        if not self._accept('pressure', stamp_ns, error, now):
            return
        kpa = pressure_pa / 1e3
        tyre = self.filter.config.tyre
        if not tyre.pressure_min_kpa <= kpa <= tyre.pressure_max_kpa:
            self.rejections['pressure']['out_of_range'] += 1
            return
        if self.pressure_kpa is None or self._pressure_stamp is None:
            self.pressure_kpa = kpa
        else:
            if stamp_ns <= self._pressure_stamp:
                self.rejections['pressure']['out_of_order'] += 1
                return
            tau = self.values['pressure_time_constant_s']
            a = 1.0 if tau <= 0.0 else 1.0 - math.exp(
                -(stamp_ns - self._pressure_stamp) / NS / tau)
            self.pressure_kpa += a * (kpa - self.pressure_kpa)
        self._pressure_stamp = stamp_ns
        self._rx_ns['pressure'] = self._now
        if self.applied_pressure_kpa is None or abs(self.pressure_kpa
                                                    - self.applied_pressure_kpa) > 0.5:
            self.filter.set_tyre_pressure(self.pressure_kpa)
            self.applied_pressure_kpa = self.pressure_kpa

    # -- position measurements ------------------------------------------------------------
    def on_position(self, sensor, stamp_ns, z, error=None, now=None):
        """A ``sensor`` ('wheel', 'deflection') measurement z = [position (m), (velocity,
        m/s)]; returns the :class:`Output` to publish once every live sensor has reported
        this stamp, else None (the outputs of queued messages it handles first: flush)."""
        self._drain()
        return self._on_position_at(sensor, stamp_ns, z, error, now)

    def _on_position_at(self, sensor, stamp_ns, z, error, now):
        self._handled += 1
        if not self._accept(sensor, stamp_ns, error, now):
            return None
        t = stamp_ns
        if self.filter_time_ns is None:
            self._pending[sensor] = (t, z)
            if len(self._pending) == len(POSITION_SENSORS):
                self.filter.reset(self._pending['wheel'][1], self._pending['deflection'][1],
                                  self.load_at(t))
                self.filter_time_ns = max(s for s, _ in self._pending.values())
                self._pending = {}
                self._history.clear()
                self._history.push(self.filter_time_ns, self.filter.snapshot())
            self._rx_ns[sensor] = self._now
            return None
        if self._settle_until_ns is not None and t >= self._settle_until_ns:
            self._settle_until_ns = None
            self.filter.hold_parameters = False
        if sensor == 'deflection' and t >= self.filter_time_ns:
            self._contact(t, z)
        if t < self.filter_time_ns:
            return self._late(sensor, t, z)
        if t > self.filter_time_ns:
            self._predict(self.filter_time_ns, t)
            self.filter_time_ns = t
            if self._last_pos_stamp is not None:
                period = (t - self._last_pos_stamp) / NS
                self.period_s = period if self.period_s is None else (
                    0.95 * self.period_s + 0.05 * period)
            self._last_pos_stamp = t
            self._history.push(t, self.filter.snapshot())
        self._update(sensor, z, count=True)
        entry = self._history.newest
        entry.measurements.append((sensor, z))
        self.reported[sensor] = t
        self._rx_ns[sensor] = self._now
        return self._output_if_complete(entry)

    def _lifted(self, t, deflection):
        """The measured deflection says the tyre is off the soil: its free reach
        delta + fa / Kt(p) (the plant's contact rule, core/plant.py: in contact while
        Kt delta + fa >= 0) is a gap of more than ``lift_off_gap_m``, while the measured load
        is at least LIFT_OFF_MIN_LOAD of the nominal one (near zero load nothing is gated:
        the model holds, and a resting wheel's noisy deflection must not read as a flight).
        In contact the reach is never negative, so under load a false lift-off needs a
        4-sigma sensor error beyond the whole static deflection."""
        gap = self.values['lift_off_gap_m']
        if gap <= 0.0 or self.load_at(t) < LIFT_OFF_MIN_LOAD * self.values['nominal_load_n']:
            return False
        kt = self.filter.model.nominal_elements.kt
        return deflection[0] + self.force_at(t) / kt < -gap

    def _contact(self, t, deflection):
        """Lift-off and touch-down from a deflection measurement at t: airborne, the filter
        predicts with its airborne model (no tyre and no actuator force, as the plant) and
        holds ln K and the mass scale, and the estimates are flagged invalid; after the
        touch-down the stiffness stays held and flagged for ``touch_down_settle_s`` (the
        landing's transient is not a soil change)."""
        lifted = self._lifted(t, deflection)
        if lifted and self.airborne_ns is None:
            self.airborne_ns = t
            self.lift_offs += 1
            self.filter.hold_parameters = True
        elif not lifted and self.airborne_ns is not None:
            self.airborne_ns = None
            self.touch_downs += 1
            self._settle_until_ns = t + int(self.values['touch_down_settle_s'] * NS)
        if self.airborne_ns is not None:
            self.airborne_measurements += 1

    def _late(self, sensor, t, z):
        """A measurement stamped before the filter's time: re-run the filter from the prior
        at or before its stamp over every measurement kept (the output of its stamp if that
        completes it), or reject it as older than the history."""
        h = self._history
        i = h.locate(t)
        if i is None:
            self.rejections[sensor]['older_than_history'] += 1
            return None
        self.late_measurements += 1
        self.filter.restore(h[i].prior)
        first = i
        if h[i].t_ns < t:
            i += 1
            h.insert(i, t, None, [])
        new = (sensor, z)
        h[i].measurements.append(new)
        self._rx_ns[sensor] = self._now
        out = None
        for j in range(first, len(h)):
            entry = h[j]
            if j > first:
                self._predict(h[j - 1].t_ns, entry.t_ns)
                entry.prior = self.filter.snapshot()
                self.replayed_steps += 1
            for m in entry.measurements:
                self._update(*m, count=m is new)
            if j == i:
                out = self._output_if_complete(entry)
        return out

    def _update(self, sensor, z, count=False):
        """One filter update; ``count``: count its rejection (not again on a re-run)."""
        result = self.filter.update(sensor, z)
        if count and not result.accepted and result.reason in FILTER_REJECTIONS:
            self.rejections[sensor][result.reason] += 1
        if result.accepted or result.reason == 'gated':
            # A rejected (non-finite, impossible) measurement has no meaningful innovation:
            # the last one stays.
            self._last_innovation[sensor] = result

    def _innovations(self):
        """((position innovations), (velocity innovations), (NIS)) of the position sensors'
        latest updates: 0 before the first update, for a velocity that was not measured and
        for anything not finite (outputs are never non-finite)."""
        position, velocity, nis = [], [], []
        for sensor in POSITION_SENSORS:
            result = self._last_innovation[sensor]
            if result is None:
                y, n = (), 0.0
            else:
                y, n = result.innovation.tolist(), result.nis
            y = [v if math.isfinite(v) else 0.0 for v in y[:2]] + [0.0] * (2 - len(y[:2]))
            position.append(y[0])
            velocity.append(y[1])
            nis.append(float(n) if math.isfinite(n) else 0.0)
        return tuple(position), tuple(velocity), tuple(nis)

    def _output_if_complete(self, entry):
        """The output of an entry's stamp once every live position sensor has reported it
        (None before, and for a stamp older than the last output's)."""
        t = entry.t_ns
        if (self._out_stamp is not None and t < self._out_stamp) or not self._all_reported(
                entry.measurements):
            return None
        if self.bekker.due(t):
            self._sample_bekker(t)
        rate = self.values['publish_rate_hz']
        if rate > 0.0 and self._out_stamp is not None and self.period_s is not None and (
                t - self._out_stamp < (1.0 / rate - 0.5 * self.period_s) * NS):
            # Not due: the estimates go out at their own rate (every update still happens).
            self.decimated += 1
            return None
        out = self._output(t, age_ns=self._now - t, now=self._now,
                           invalid=self.airborne_ns is not None)
        if out is not None:
            self._out_stamp = t
            self._age_ns = out.age_ns
            self._age_max_ns = max(self._age_max_ns, out.age_ns)
        return out

    def callback_done(self, elapsed_s, measurements=1):
        """Record how long a position callback took (s) per position measurement it
        handled (a burst handles several, a queued one none: not recorded); longer than half
        the measurement period is an overrun (two position measurements per period)."""
        if measurements <= 0:
            return
        per = elapsed_s / measurements
        self.callback_us.append(per * 1e6)
        if self.period_s is not None and per > self.period_s / 2:
            self.overruns += 1

    def _sample_bekker(self, t):
        """Offer the stamp's sinkage to the Bekker fit (core/bekker_online.py decides whether
        it is steady); a model change or a reset of the filter (a new soil) restarts it."""
        epoch = self.filter.counters.get('model_change', 0) + self.resets
        if epoch != self._bekker_epoch:
            self._bekker_epoch = epoch
            self.bekker.reset()
        x = self.filter.x
        window = int(self.bekker.rule.load_window_s * NS)
        why = self.bekker.offer(
            t, float(x[1]), float(x[4]), self.pressure_kpa or self.values['nominal_pressure_kpa'],
            self.load_at(t), self.load_at(t - window),
            usable=self.airborne_ns is None and self.estimate_valid(False, now=self._now))
        if why is not None:
            self.bekker_skipped[why] += 1

    def _predict(self, t0, t1):
        """Predict the filter from t0 to t1 (ns) with the inputs at t0."""
        self.filter.predict((t1 - t0) / NS, self.load_at(t0), self.force_at(t0),
                            contact=self.airborne_ns is None)

    def _all_reported(self, measurements):
        """Every live position sensor is among those of ``measurements`` (a stamp's
        ``[(sensor, z), ...]``)."""
        if len(measurements) == 2 and measurements[0][0] != measurements[1][0]:
            return True             # the common case: both sensors (there are two)
        sensors = {m[0] for m in measurements}
        timeout = self._sensor_timeout_ns
        now = self._now
        for sensor in POSITION_SENSORS:
            if sensor in sensors:
                continue
            rx = self._rx_ns.get(sensor)
            if rx is not None and now - rx <= timeout:
                return False
        return True

    def silence_ns(self, now=None):
        """How long the position sensors have been silent (ns, node clock, or at ``now``):
        the younger of their last messages; None until both have reported."""
        now = self._clock() if now is None else now
        ages = [now - self._rx_ns[s] for s in POSITION_SENSORS if s in self._rx_ns]
        return min(ages) if len(ages) == len(POSITION_SENSORS) else None

    def watch(self):
        """Predict-only while both position sensors are silent beyond ``sensor_timeout_s``:
        a forecast of the filter to the node clock's time, the filter itself staying at its
        last measurement; returns the :class:`Output` to publish or None."""
        self._drain()
        if self.filter_time_ns is None:
            return None
        silence = self.silence_ns()
        if silence is None or silence <= self._sensor_timeout_ns:
            return None
        now = self._clock()
        if now <= self.filter_time_ns or (self._forecast_ns is not None
                                          and now <= self._forecast_ns):
            return None
        snap = self.filter.snapshot()
        self._predict(self.filter_time_ns, now)
        self.predict_only_steps += 1
        out = self._output(now, now=now)
        self.filter.restore(snap)
        self._forecast_ns = now
        return out

    # -- outputs --------------------------------------------------------------------------
    def estimate_valid(self, stiffness=True, estimate=None, now=None):
        """Initialised, position sensors fresh and filter healthy; for the stiffness also
        converged (relative sigma below ``valid_stiffness_rel_sigma``). ``estimate``: the
        filter's current one if already computed; ``now``: the node clock's time if read.

        Sinkage and deflection do not wait for the stiffness: they are observed directly
        (Zs = Zw - delta), and a stiffness still converging (after a terrain or pressure
        change) must not put the controller into its safe state.
        """
        if self.filter_time_ns is None or self.airborne_ns is not None:
            return False
        silence = self.silence_ns(now)
        if silence is None or silence > self.values['invalid_after_s'] * NS:
            return False
        if not stiffness and estimate is None:
            return bool(self.filter.valid)      # what estimate().valid says, without one
        e = self.filter.estimate() if estimate is None else estimate
        if not e.valid:
            return False
        return not stiffness or self._stiffness_converged(e)

    def _stiffness_converged(self, e):
        """The stiffness of a valid estimate ``e`` is usable: not settling after a
        touch-down, relative sigma below ``valid_stiffness_rel_sigma``."""
        return self._settle_until_ns is None and bool(
            e.stiffness_sigma_n_per_m
            <= self.values['valid_stiffness_rel_sigma'] * e.stiffness_n_per_m)

    def _output(self, t_ns, age_ns=0, now=None, invalid=False):
        """The estimates to publish at t (``age_ns`` old, at node-clock time ``now``; flagged
        invalid with ``invalid``), or None (counted) if any is not finite."""
        e = self.filter.estimate()
        if not all(map(math.isfinite, (
                e.sinkage_m, e.sinkage_sigma_m, e.deflection_m, e.deflection_sigma_m,
                e.stiffness_n_per_m, e.stiffness_sigma_n_per_m, *e.state.tolist()))):
            # The core re-initialises on a non-finite state; never publish one.
            self.rejections['wheel']['non_finite_estimate'] += 1
            return None
        valid = not invalid and self.estimate_valid(stiffness=False, estimate=e, now=now)
        self.published += 1
        position, velocity, nis = self._innovations()
        return Output(stamp_ns=t_ns, estimate=e, valid=valid,
                      stiffness_valid=valid and self._stiffness_converged(e),
                      innovation_position=position, innovation_velocity=velocity, nis=nis,
                      age_ns=age_ns)

    def take_bekker(self):
        """The Bekker estimate (core.bekker_online.BekkerEstimate) after a new steady sample,
        once (oldest first after a burst); else None."""
        if self._bekker_ready:
            return self._bekker_ready.pop(0)
        return self.bekker.take()

    def _restart(self, why):
        """Forget the filter time: the next measurements re-initialise the filter."""
        self.filter_time_ns = None
        self._pending = {}
        self.reported = {}
        self._history.clear()
        self.airborne_ns = None
        self._settle_until_ns = None
        self.filter.hold_parameters = False
        self._out_stamp = self._forecast_ns = None
        self._latest = {}
        self.resets += 1
        return f'estimator re-initialised: {why}'

    def reset(self):
        """The reset service: re-initialise on the next wheel and deflection measurements;
        returns the log line."""
        self._drain()
        self.filter.reset(reason='service')
        return self._restart('reset service')

    def status(self, parameters=None):
        """The diagnostics (:class:`Status`); ``parameters`` are the node's parameter
        counters (``parameter_rejections``, ``last_parameter_rejection``) to include."""
        self._drain()
        f = self.filter
        e = f.estimate()
        problems = []
        silence = self.silence_ns()
        v = self.values
        timeout = v['sensor_timeout_s'] * NS
        if self.filter_time_ns is None:
            problems.append('waiting for wheel and deflection measurements')
        elif silence is not None and silence > timeout:
            problems.append(f'position sensors silent for {silence / NS:.2f} s (predict-only)')
        silent = ('load', 'pressure') + (
            ('actuator_force',) if v['force_input'] == 'measured' else ())
        for s in silent:
            rx = self._rx_ns.get(s)
            if rx is None or self._clock() - rx > timeout:
                problems.append(f'{s} sensor silent')
        if f.nis_state == 'high':
            problems.append('NIS above its chi-square bound')
        # nis_state 'low' (over-conservative: the noise parameters are larger than the
        # innovations show) is reported in the values only: it is safe.
        age_max = self._age_max_ns / NS
        self._age_max_ns = 0
        if age_max > v['sensor_timeout_s']:
            problems.append(f'estimates up to {age_max:.2f} s old (inputs lagged; '
                            f'{self.late_measurements} late measurements re-run)')
        if self.airborne_ns is not None:
            problems.append('wheel airborne (the tyre carries no load): estimates flagged '
                            'invalid, stiffness held')
        if self.overruns:
            problems.append(f'{self.overruns} callbacks longer than half the measurement '
                            'period (not keeping up)')
        cb = sorted(self.callback_us)
        values = {
            'valid': self.estimate_valid(), 'sinkage_m': e.sinkage_m,
            'sinkage_sigma_m': e.sinkage_sigma_m, 'deflection_m': e.deflection_m,
            'stiffness_n_per_m': e.stiffness_n_per_m,
            'stiffness_sigma_n_per_m': e.stiffness_sigma_n_per_m,
            'mass_scale': math.exp(f.x[7]), 'q_scale': f.q_scale,
            'nis_window_mean': f.last_nis_window_mean, 'nis_state': f.nis_state,
            'measurement_period_s': self.period_s or 0.0,
            'callback_us_mean': sum(cb) / len(cb) if cb else 0.0,
            'callback_us_max': cb[-1] if cb else 0.0,
            'callback_us_p99': cb[int(0.99 * (len(cb) - 1))] if cb else 0.0,
            'overruns': self.overruns, 'published': self.published,
            'predict_only_steps': self.predict_only_steps, 'resets': self.resets,
            'estimate_age_s': (self._age_ns or 0) / NS, 'estimate_age_max_s': age_max,
            'late_measurements': self.late_measurements,
            'replayed_steps': self.replayed_steps, 'history_entries': len(self._history),
            'decimated': self.decimated, 'airborne': self.airborne_ns is not None,
            'lift_offs': self.lift_offs, 'touch_downs': self.touch_downs,
            'airborne_measurements': self.airborne_measurements,
            'tyre_pressure_kpa': self.applied_pressure_kpa or v['nominal_pressure_kpa'],
        }
        b = self.bekker.estimate()
        values.update({'bekker_samples': b.samples if b else 0,
                       'bekker_k': b.k if b else 0.0, 'bekker_n': b.n if b else 0.0,
                       'bekker_n_identified': bool(b and b.n_identified),
                       'bekker_resets': self.bekker.resets,
                       'bekker_soil_changes': self.bekker.soil_changes})
        for why, count in sorted(self.bekker_skipped.items()):
            values[f'bekker_skipped_{why}'] = count
        values.update(parameters or {})
        for key, count in sorted(f.counters.items()):
            values[f'filter_{key}'] = count
        for key, count in sorted(f.reinit_reasons.items()):
            values[f'reinit_{key}'] = count
        values['force_input'] = v['force_input']
        values['force_input_n'] = self.force_at(self.filter_time_ns or 0)
        for topic in INPUT_TOPICS:
            values[f'{topic}_received'] = self.received[topic]
            for reason, count in sorted(self.rejections[topic].items()):
                values[f'{topic}_rejected_{reason}'] = count
        return Status('warn' if problems else 'ok',
                      '; '.join(problems) if problems else 'tracking', values)

    def filter_events(self):
        """A WARN line when the filter re-initialised, took a model change or clamped its
        parameters since the last call (once per diagnostics period), else None."""
        f = self.filter
        now = {f'filter_{k}': f.counters.get(k, 0) for k in LOGGED_EVENTS}
        now.update({f'reinit_{k}': n for k, n in f.reinit_reasons.items()})
        last = self._logged_events
        # A filter replaced (nominal_profile changed) starts its counters again.
        changes = {k: n - last.get(k, 0) for k, n in now.items() if n > last.get(k, 0)}
        self._logged_events = now
        if not changes:
            return None
        e = f.estimate()
        return ('estimator: ' + ', '.join(f'{k} +{n}' for k, n in sorted(changes.items()))
                + f' since the last report; stiffness {e.stiffness_n_per_m:.4g} N/m, '
                f'sinkage {e.sinkage_m * 1e3:.1f} mm')
