"""ROS-free pieces of the simulator and the estimator's inputs: sensor noise, publish
decimation, terrain scripts, commands, stamped input histories.

Everything here is plain Python/numpy so it can be tested without rclpy:

* :class:`NoiseSource`: seeded, reproducible Gaussian noise, one independent stream per sensor
  (numpy ``SeedSequence.spawn``), drawn in blocks so a sample costs an index increment;
* :class:`RateDivider`: publish every k-th internal step (a sensor rate as an integer
  decimation of the internal step rate, with the achieved rate reported);
* :class:`TerrainSequence`: a scripted list of ``"TIME_S:PROFILE"`` terrain changes;
* :class:`CommandChannel`: validation of actuator commands (finite, within limits, plausible
  stamp, in order) with rejection counters by reason, and the command watchdog that drops a
  command older than a timeout;
* :class:`StampedHistory`: the recent samples of a measured input (load, actuator force),
  looked up by stamp ("the value measured at or before t").

Times are integer nanoseconds where they are compared (stamps), floats in seconds elsewhere.
"""

from collections import Counter, deque
import math

import numpy as np

from .errors import ParameterError

#: The simulated sensors, in the order their noise streams are spawned from the seed.
SENSOR_STREAMS = ('wheel_position', 'wheel_velocity', 'deflection_position',
                  'deflection_velocity', 'load', 'pressure', 'actuator_force')
# (New streams go at the end: SeedSequence.spawn gives child i the same stream whatever the
# count, so adding one leaves the others' noise unchanged for a given seed.)

#: Reasons a command is rejected (stable keys for counters and diagnostics).
REJECTION_REASONS = ('non_finite', 'out_of_range', 'zero_stamp', 'future_stamp', 'stale_stamp',
                     'out_of_order')

NS = 1_000_000_000


class NoiseSource:
    """Seeded standard-normal noise, drawn from numpy's default generator in blocks.

    ``sample(std)`` returns one N(0, std^2) value. Scaling pre-drawn standard normals keeps
    the stream reproducible when the standard deviation changes at runtime.
    """

    def __init__(self, seed_sequence, block=4096):
        self._rng = np.random.default_rng(seed_sequence)
        self._block = int(block)
        self._buffer = self._rng.standard_normal(self._block).tolist()
        self._index = 0

    def standard(self):
        """One standard-normal draw."""
        if self._index >= self._block:
            self._buffer = self._rng.standard_normal(self._block).tolist()
            self._index = 0
        value = self._buffer[self._index]
        self._index += 1
        return value

    def sample(self, std):
        """One draw of N(0, std^2); std = 0 gives exactly 0 (and still advances the stream)."""
        return std * self.standard()


def noise_streams(seed, names=SENSOR_STREAMS):
    """Independent :class:`NoiseSource` per name, all derived from one integer seed."""
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    return {name: NoiseSource(child) for name, child in zip(names, children)}


class RateDivider:
    """Decide on which internal steps a stream publishes: every ``period_steps``-th step.

    Counting from the start, the k-th publication follows step ``k * period_steps``, so stamps
    fall on multiples of the period in simulated time.

    The period is ``round(1 / (rate_hz * dt_s))`` steps (at least 1), so the achieved rate
    ``rate_hz_actual`` is the internal step rate divided by an integer; a requested rate above
    the step rate is an error.
    """

    def __init__(self, rate_hz, dt_s):
        self.period_steps = 1
        self._countdown = None
        self._dt = float(dt_s)
        self.set_rate(rate_hz)

    def set_rate(self, rate_hz):
        """Change the rate; the next publication is at most one new period away."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ParameterError(f'RateDivider.rate_hz = {rate_hz} must be finite and > 0')
        step_rate = 1.0 / self._dt
        if rate_hz > step_rate * (1.0 + 1e-9):
            raise ParameterError(f'RateDivider.rate_hz = {rate_hz:g} is above the internal '
                                 f'step rate {step_rate:g} Hz')
        self.period_steps = max(1, int(round(step_rate / rate_hz)))
        # First publication after one period (stamps at multiples of the period from t = 0).
        self._countdown = self.period_steps if self._countdown is None else min(
            self._countdown, self.period_steps)

    @property
    def rate_hz_actual(self):
        """The achieved rate in Hz (in simulated time)."""
        return 1.0 / (self.period_steps * self._dt)

    def tick(self):
        """Count one internal step; True if the stream publishes on it."""
        self._countdown -= 1
        if self._countdown <= 0:
            self._countdown = self.period_steps
            return True
        return False


def parse_terrain_entry(index, entry):
    """``"TIME_S:PROFILE"`` -> (time_s, profile); errors name the entry."""
    where = f'terrain_sequence[{index}] = {entry!r}'
    if not isinstance(entry, str) or ':' not in entry:
        raise ParameterError(f'{where}: expected "TIME_S:PROFILE", e.g. "10.0:lete_sand"')
    time_text, profile = (part.strip() for part in entry.split(':', 1))
    try:
        time_s = float(time_text)
    except ValueError:
        raise ParameterError(f'{where}: time {time_text!r} is not a number') from None
    if not math.isfinite(time_s) or time_s < 0.0:
        raise ParameterError(f'{where}: time {time_s} must be finite and >= 0')
    if not profile:
        raise ParameterError(f'{where}: the profile name is empty')
    return time_s, profile


class TerrainSequence:
    """A scripted list of terrain changes ``(time_s, profile)``, sorted by time.

    ``known`` (optional) is a collection of valid profile names; an unknown one is an error
    naming the entry. :meth:`due` pops the changes whose time has come.
    """

    def __init__(self, entries=(), known=None):
        parsed = [parse_terrain_entry(i, e) for i, e in enumerate(entries or ())]
        if known is not None:
            for i, (_, profile) in enumerate(parsed):
                if profile not in known:
                    raise ParameterError(
                        f'terrain_sequence[{i}]: unknown soil profile {profile!r}; known '
                        'profiles: ' + ', '.join(sorted(known)))
        self.entries = sorted(parsed, key=lambda item: item[0])
        self._next = 0

    def skip_until(self, time_s):
        """Drop the changes scheduled before ``time_s`` (a sequence set while running)."""
        while self._next < len(self.entries) and self.entries[self._next][0] < time_s:
            self._next += 1

    @property
    def pending(self):
        """The changes still to come."""
        return self.entries[self._next:]

    @property
    def next_time_s(self):
        """Time of the next change, or +inf."""
        return self.entries[self._next][0] if self._next < len(self.entries) else math.inf

    def due(self, time_s, eps=1e-12):
        """Pop and return the profiles of all changes with time <= ``time_s`` (in order)."""
        out = []
        while self._next < len(self.entries) and self.entries[self._next][0] <= time_s + eps:
            out.append(self.entries[self._next][1])
            self._next += 1
        return out


class CommandRejected(ValueError):
    """A command failed validation; ``reason`` is one of :data:`REJECTION_REASONS`."""

    def __init__(self, reason, message):
        super().__init__(message)
        self.reason = reason


class CommandChannel:
    """One actuator command input: validation, rejection counters and the watchdog.

    A command is accepted if its value is finite and inside ``[low, high]`` and its stamp is
    not zero, not more than ``max_future_s`` ahead of now, not older than ``timeout_s`` and not
    older than the last accepted command. :meth:`current` returns the last accepted value while
    it is younger than ``timeout_s`` and ``None`` once it is stale (the watchdog): the caller
    falls back to its passive value. ``timeouts`` counts the transitions into the timed-out
    state; ``state`` is ``'waiting'`` (nothing accepted yet), ``'ok'`` or ``'timeout'``.
    """

    def __init__(self, name, low, high, timeout_s, max_future_s=0.05):
        self.name = name
        self.rejections = Counter({reason: 0 for reason in REJECTION_REASONS})
        self.accepted = 0
        self.timeouts = 0
        self.state = 'waiting'
        self.last_reason = ''
        self._value = None
        self._stamp_ns = None
        self.configure(low, high, timeout_s, max_future_s)

    def configure(self, low, high, timeout_s, max_future_s=0.05):
        """Change limits and timing (runtime reconfiguration)."""
        if not low <= high:
            raise ParameterError(f'CommandChannel {self.name}: low = {low:g} must not exceed '
                                 f'high = {high:g}')
        if not (timeout_s > 0.0 and max_future_s >= 0.0):
            raise ParameterError(f'CommandChannel {self.name}: timeout_s = {timeout_s:g} must '
                                 f'be > 0 and max_future_s = {max_future_s:g} >= 0')
        self.low, self.high = float(low), float(high)
        self.timeout_ns = int(round(timeout_s * NS))
        self.max_future_ns = int(round(max_future_s * NS))

    def reject(self, reason, message=''):
        """Count a rejection found elsewhere (e.g. a malformed message)."""
        self.rejections[reason] += 1
        self.last_reason = f'{reason}: {message}' if message else reason

    def validate(self, value, stamp_ns, now_ns):
        """Return the value as float or raise :class:`CommandRejected`."""
        value = float(value)
        if not math.isfinite(value):
            raise CommandRejected('non_finite', f'{self.name} value is {value}')
        if value < self.low or value > self.high:
            raise CommandRejected('out_of_range', f'{self.name} value {value:g} is outside '
                                  f'[{self.low:g}, {self.high:g}]')
        if stamp_ns == 0:
            raise CommandRejected('zero_stamp', f'{self.name} header.stamp is zero')
        if stamp_ns - now_ns > self.max_future_ns:
            raise CommandRejected('future_stamp', f'{self.name} header.stamp is '
                                  f'{(stamp_ns - now_ns) / NS:.3f} s in the future')
        if now_ns - stamp_ns > self.timeout_ns:
            raise CommandRejected('stale_stamp', f'{self.name} header.stamp is '
                                  f'{(now_ns - stamp_ns) / NS:.3f} s old (timeout '
                                  f'{self.timeout_ns / NS:.3f} s)')
        if self._stamp_ns is not None and stamp_ns < self._stamp_ns:
            raise CommandRejected('out_of_order', f'{self.name} header.stamp is '
                                  f'{(self._stamp_ns - stamp_ns) / NS:.3f} s older than the '
                                  'last accepted command')
        return value

    def offer(self, value, stamp_ns, now_ns):
        """Validate and store a command; return None if accepted, else the reason key."""
        try:
            value = self.validate(value, stamp_ns, now_ns)
        except CommandRejected as exc:
            self.reject(exc.reason, str(exc))
            return exc.reason
        self._value, self._stamp_ns = value, int(stamp_ns)
        self.accepted += 1
        self.state = 'ok'
        return None

    def current(self, now_ns):
        """The last accepted value if it is fresh, else None (watchdog fallback)."""
        if self._value is None:
            return None
        if now_ns - self._stamp_ns > self.timeout_ns:
            self._value = None
            self.state = 'timeout'
            self.timeouts += 1
            return None
        return self._value

    def clear(self):
        """Forget the last command (e.g. on an actuation change), keeping the counters."""
        self._value = None
        self._stamp_ns = None
        if self.state == 'ok':
            self.state = 'waiting'

    @property
    def last_stamp_ns(self):
        """Stamp of the last accepted command (None before the first)."""
        return self._stamp_ns

    @property
    def rejected_total(self):
        """All rejections of this channel."""
        return sum(self.rejections.values())


class StampedHistory:
    """The last ``maxlen`` samples of a measured input, in stamp order, looked up by stamp.

    ``append`` refuses a sample stamped before the newest one (returns False: out of order);
    ``at(t)`` is the newest sample stamped at or before t (the oldest known if all are later,
    ``default`` if there is none); ``age_ns(t)`` is how old the newest sample is at t.
    """

    def __init__(self, maxlen=64):
        self._samples = deque(maxlen=int(maxlen))

    def __len__(self):
        return len(self._samples)

    def clear(self):
        self._samples.clear()

    def append(self, stamp_ns, value):
        if self._samples and stamp_ns < self._samples[-1][0]:
            return False
        self._samples.append((int(stamp_ns), float(value)))
        return True

    def at(self, t_ns, default=0.0):
        if not self._samples:
            return default
        for stamp, value in reversed(self._samples):
            if stamp <= t_ns:
                return value
        return self._samples[0][1]

    def age_ns(self, t_ns):
        """t minus the newest stamp (None without samples)."""
        return None if not self._samples else t_ns - self._samples[-1][0]
