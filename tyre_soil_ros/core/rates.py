"""Publish decimation: a sensor rate as an integer division of the internal step rate."""

import math

from .errors import ParameterError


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

    @property
    def steps_to_next(self):
        """Internal steps until the next publication (1: the next step publishes)."""
        return self._countdown

    def tick(self):
        """Count one internal step; True if the stream publishes on it."""
        self._countdown -= 1
        if self._countdown <= 0:
            self._countdown = self.period_steps
            return True
        return False
