"""The rule of loop.deafness.DeafWatch on a driven clock: a topic matched with publishers
the ROS graph does not list, for deaf_exit_s without a break, makes the node deaf; a listed
or an unmatched publisher, a break, or 0 does not."""

from tyre_soil_ros.loop.deafness import DeafWatch


def first_deaf(watch, topics_at, t0, t1, step=1.0):
    """The first time in [t0, t1] (every ``step`` s) at which the watch says deaf, and why."""
    t = t0
    while t <= t1 + 1e-9:
        why = watch.check(t, topics_at(t))
        if why:
            return t, why
        t += step
    return None


def test_matched_and_never_listed_for_the_wait_is_deaf():
    watch = DeafWatch(10.0)
    got = first_deaf(watch, lambda t: {'/sensors/wheel': (1, 0), '/sensors/load': (1, 1)},
                     0.0, 60.0)
    assert got is not None and got[0] == 10.0
    assert got[1].startswith('/sensors/wheel: matched with 1 publisher(s) for 10.0 s')


def test_a_listed_or_unmatched_publisher_is_not_deafness():
    watch = DeafWatch(2.0)
    assert first_deaf(watch, lambda t: {'/a': (1, 1), '/b': (0, 0), '/c': (0, 3)},
                      0.0, 100.0) is None


def test_a_break_in_the_deafness_starts_it_again():
    watch = DeafWatch(5.0)
    # Listed at t = 4: the unheard spell of 0-3 s does not count towards the next one.
    got = first_deaf(watch, lambda t: {'/a': (2, 1 if t == 4.0 else 0)}, 0.0, 30.0)
    assert got[0] == 10.0                     # 5 s after it started again at t = 5
    watch = DeafWatch(5.0)
    got = first_deaf(watch, lambda t: {'/a': (1, 0)} if t != 3.0 else {}, 0.0, 30.0)
    assert got[0] == 9.0                      # the topic's subscription went at t = 3


def test_zero_disables_and_a_new_wait_applies_at_once():
    watch = DeafWatch(0.0)
    assert first_deaf(watch, lambda t: {'/a': (1, 0)}, 0.0, 100.0) is None
    watch.after_s = 3.0
    assert first_deaf(watch, lambda t: {'/a': (1, 0)}, 101.0, 200.0)[0] == 104.0
