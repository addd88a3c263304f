"""Is the plant applying the commanded force? The controller's check of its actuator.

A command the plant never receives (discovery not finished, a broken link, an actuator that
is off or in another actuation mode) leaves the loop open while the controller's integrator
keeps integrating the error: when the plant finally obeys, it gets the wound-up force at once
(on dense sand a 0.3 s deaf plant gets 37 kN and the wheel swings up by about 0.1 m; the
run is :func:`tyre_soil_ros.core.tuning.run_loop` with ``deaf_s``). Counting matched
subscribers does not prove delivery: reliable delivery needs both endpoints matched, and the
writer can see the reader before the reader has seen the writer.

The proof is the plant's own measurement of the force it applied (``sensors/actuator_force``,
an actuator load cell). :class:`ActuatorCheck` compares each measurement, stamped at the end
of the interval it covers, with the commands published from ``window_s`` before that stamp
(the one in force then included) until the measurement was received: ``window_s`` is the
longest expected delay from publishing a command to its effect being measured (transport,
the plant's step, an actuator lag), and the span runs up to the reception, not the stamp,
because a plant that integrates in batches (the simulator catches up on its steps at each
timer tick and stamps them back over the tick) applies to a step stamped T a command it
received after T. The plant *follows* while the measured force lies within the span of those
commands widened by ``tolerance_n``; a measurement further off marks it *not following*, and
it follows again once a measurement lies within ``tolerance_n / 4`` of the span (hysteresis).

While the plant does not follow, :meth:`ActuatorCheck.limits` confines the controller's
output to ``applied +- tolerance_n / 2``: the PID's back-calculation anti-windup then tracks
the force the plant really applies (Astrom & Hagglund, "Advanced PID Control", 2006,
sec. 3.5: anti-windup with the actuator output measured), so a plant that starts to obey gets
at most half the tolerance away from what it already applies. Before any measurement, or
when the measurement stops for ``stale_s``, nothing is known and nothing is limited.

ROS-free: times are integer nanoseconds on one clock (the controller's node clock and the
plant's stamps; with ``use_sim_time`` both are sim time).
"""

from collections import deque

from .params import check

NS = 1_000_000_000


class ActuatorCheck:
    """The commands published and the force measured; see the module docstring."""

    def __init__(self, tolerance_n=2000.0, window_s=0.1, stale_s=1.0):
        self._commands = deque()          # (publish time ns, force N), oldest first
        self.configure(tolerance_n, window_s, stale_s)
        self.reset()

    def configure(self, tolerance_n, window_s, stale_s):
        """Change the tolerance (N), window (s) and staleness (s); the state is kept."""
        self.tolerance_n = check('ActuatorCheck', 'tolerance_n', tolerance_n, 0.0, 1e7,
                                 low_open=True)
        self.window_ns = int(check('ActuatorCheck', 'window_s', window_s, 0.0, 60.0,
                                   low_open=True) * NS)
        self.stale_ns = int(check('ActuatorCheck', 'stale_s', stale_s, 0.0, 3600.0,
                                  low_open=True) * NS)

    def reset(self):
        """Forget the commands and the measurement (e.g. the actuation changed)."""
        self._commands.clear()
        self.following = None             # None: unknown
        self.applied_n = None
        self.measured_ns = None
        self.offset_n = 0.0               # distance of the last measurement from the span
        self.episodes = 0                 # times the plant was found not following

    def commanded(self, t_ns, force_n):
        """A command of ``force_n`` was published at ``t_ns``."""
        t_ns = int(t_ns)
        commands = self._commands
        if commands and t_ns < commands[-1][0]:
            t_ns = commands[-1][0]        # the clock jumped back: keep the order
        commands.append((t_ns, float(force_n)))
        # Keep one command older than the longest window a measurement can ask for.
        horizon = t_ns - self.window_ns - self.stale_ns
        while len(commands) > 1 and commands[1][0] <= horizon:
            commands.popleft()

    def span(self, stamp_ns, received_ns=None):
        """(lowest, highest) command that can be in a measurement stamped ``stamp_ns`` and
        received at ``received_ns`` (default: the stamp), None if none."""
        start = stamp_ns - self.window_ns
        until = stamp_ns if received_ns is None else max(stamp_ns, received_ns)
        low = high = None
        for t, force in reversed(self._commands):
            if t > until:
                continue
            low = force if low is None else min(low, force)
            high = force if high is None else max(high, force)
            if t <= start:                # the command in force when the window began
                break
        return None if low is None else (low, high)

    def measured(self, stamp_ns, force_n, received_ns=None):
        """The plant measured ``force_n`` applied over the interval ending at ``stamp_ns``;
        the measurement was received at ``received_ns`` (default: the stamp).

        Returns True when this measurement found the plant not following, or following
        again after it did not (the first comparison finding it following is no news).
        """
        self.applied_n = float(force_n)
        self.measured_ns = int(stamp_ns)
        span = self.span(stamp_ns, received_ns)
        if span is None:                  # nothing commanded yet: nothing to compare
            return False
        self.offset_n = max(span[0] - force_n, force_n - span[1], 0.0)
        before = self.following
        if self.following is not False:
            self.following = self.offset_n <= self.tolerance_n
            if not self.following:
                self.episodes += 1
        elif self.offset_n <= 0.25 * self.tolerance_n:
            self.following = True
        return self.following != before and (before is not None or not self.following)

    def known(self, now_ns):
        """True when a measurement no older than ``stale_s`` has been compared."""
        return (self.following is not None and self.measured_ns is not None
                and now_ns - self.measured_ns <= self.stale_ns)

    def limits(self, now_ns):
        """Output limits while the plant does not follow (``applied +- tolerance / 2``)."""
        if self.following is not False or not self.known(now_ns):
            return None
        half = 0.5 * self.tolerance_n
        return (self.applied_n - half, self.applied_n + half)
