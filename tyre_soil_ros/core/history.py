"""The recent samples of a measured input (load, actuator force), looked up by stamp."""

from bisect import bisect_right
from collections import deque


class StampedHistory:
    """The last ``maxlen`` samples of a measured input, in stamp order, looked up by stamp.

    ``append`` refuses a sample stamped before the newest one (returns False: out of order);
    ``at(t)`` is the newest sample stamped at or before t (the oldest known if all are later,
    ``default`` if there is none); ``age_ns(t)`` is how old the newest sample is at t.
    A lookup is a bisection of the stamps (the newest two are tried first: a prediction reads
    the input at the start of the interval just measured), so one ``load_window_s`` back on a
    1 kHz stream does not walk hundreds of samples.
    """

    def __init__(self, maxlen=64):
        self._samples = deque(maxlen=int(maxlen))
        self._stamps = deque(maxlen=int(maxlen))

    def __len__(self):
        return len(self._samples)

    def clear(self):
        self._samples.clear()
        self._stamps.clear()

    def append(self, stamp_ns, value):
        if self._samples and stamp_ns < self._samples[-1][0]:
            return False
        stamp_ns = int(stamp_ns)
        self._samples.append((stamp_ns, float(value)))
        self._stamps.append(stamp_ns)
        return True

    def at(self, t_ns, default=0.0):
        samples = self._samples
        if not samples:
            return default
        newest = samples[-1]
        if newest[0] <= t_ns:
            return newest[1]
        if len(samples) > 1 and samples[-2][0] <= t_ns:
            return samples[-2][1]
        # The last sample stamped at or before t (equal stamps: the latest appended).
        i = bisect_right(self._stamps, t_ns) - 1
        return samples[i][1] if i >= 0 else samples[0][1]

    def age_ns(self, t_ns):
        """t minus the newest stamp (None without samples)."""
        return None if not self._samples else t_ns - self._samples[-1][0]
