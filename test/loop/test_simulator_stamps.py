"""The simulator's sample stamps on the wall-clock lock: evenly spaced whatever the ticks'
jitter, each the time its step fell due (SimulatorLoop.advance with the tick's wall time)."""

import numpy as np

from tyre_soil_ros.loop.simulator import SimulatorLoop
from tyre_soil_ros.schemas.simulator import SCHEMA

NS = 1_000_000_000
OFFSET_NS = 1_700_000_000 * NS      # node clock (system time) minus steady clock


def make_loop(**params):
    values = {p.name: p.default for p in SCHEMA}
    values.update(terrain_sequence=[], paused=False, publish_clock=False, **params)
    return SimulatorLoop(values)


def ticks(loop, walls):
    """Run the loop's timer at the given steady-clock times; the wheel stamps (ns)."""
    stamps = []
    for wall in walls:
        n = loop.steps_due(wall)
        now_ns = OFFSET_NS + round(wall * NS)
        stamps += [s.stamp_ns for s in loop.advance(n, now_ns, wall) if s.stream == 'wheel']
    return np.asarray(stamps, dtype=np.int64)


def test_stamps_are_evenly_spaced_and_due_times_whatever_the_tick_jitter():
    # 1 kHz stream, 1 ms timer, ticks late by 0-0.45 ms (seeded): every stamp is exactly
    # 1 ms after the one before, and it is the wall time its step fell due (the anchor plus
    # k steps) on the node clock, never after the tick that published it.
    loop = make_loop(update_period_s=0.001, wheel_rate_hz=1000.0)
    rng = np.random.default_rng(3)
    walls = 50.0 + 0.001 * np.arange(400) + rng.uniform(0.0, 0.45e-3, 400)
    walls[0] = 50.0                                          # the anchor
    stamps = ticks(loop, walls)
    assert len(stamps) == loop.steps and loop.overruns == 0
    assert set(np.diff(stamps).tolist()) == {1_000_000}
    assert stamps[0] == OFFSET_NS + 50 * NS + 1_000_000      # step 1 is due 1 ms after it
    # Without the tick's wall time the steps are spread back from now: the jitter shows.
    loop = make_loop(update_period_s=0.001, wheel_rate_hz=1000.0)
    spread = []
    for wall in walls:
        n = loop.steps_due(wall)
        spread += [s.stamp_ns for s in loop.advance(n, OFFSET_NS + round(wall * NS))
                   if s.stream == 'wheel']
    assert len(set(np.diff(spread).tolist())) > 10


def test_an_overrun_re_anchors_the_stamps_without_going_back():
    # 200 Hz stream on a 5 ms timer; a 100 ms stall drops the lag (an overrun): the stamps
    # jump forward once, stay increasing and evenly spaced on either side of the jump.
    loop = make_loop(update_period_s=0.005, wheel_rate_hz=200.0)
    walls = [10.0 + 0.005 * k for k in range(20)] + [10.2 + 0.005 * k for k in range(20)]
    stamps = ticks(loop, walls)
    assert loop.overruns == 1
    steps = np.diff(stamps)
    assert (steps > 0).all()
    assert (steps == 5_000_000).sum() == len(steps) - 1
    assert steps.max() > 50_000_000
