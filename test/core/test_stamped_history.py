"""core.history.StampedHistory: a lookup by stamp is the newest sample at or before it, the
oldest when all are later, the default when empty; out-of-order samples are refused."""

import numpy as np

from tyre_soil_ros.core.history import StampedHistory


def by_scan(samples, t, default):
    """The rule written out: the last kept sample stamped at or before t."""
    if not samples:
        return default
    for stamp, value in reversed(samples):
        if stamp <= t:
            return value
    return samples[0][1]


def test_lookups_follow_the_rule_over_a_wrapped_history_with_equal_stamps():
    rng = np.random.default_rng(4)
    h = StampedHistory(maxlen=50)
    kept = []
    assert h.at(5, default=-1.0) == -1.0
    t = 1000
    for k in range(400):
        t += int(rng.choice([0, 1, 1, 2, 7]))          # equal stamps happen
        value = float(k)
        assert h.append(t, value)
        kept = (kept + [(t, value)])[-50:]
        assert len(h) == len(kept)
        for q in (t, t + 3, t - 1, t - 20, t - 60, kept[0][0], kept[0][0] - 1, 0):
            assert h.at(q, default=-1.0) == by_scan(kept, q, -1.0), (k, q)
    assert not h.append(kept[-1][0] - 1, 0.0)          # out of order: refused, nothing kept
    assert len(h) == 50 and h.at(kept[-1][0]) == kept[-1][1]
    assert h.age_ns(kept[-1][0] + 5) == 5
    h.clear()
    assert len(h) == 0 and h.at(t, default=2.5) == 2.5 and h.age_ns(t) is None
