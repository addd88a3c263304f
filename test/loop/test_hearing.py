"""The rule of loop.hearing.HearingWatch, on a driven clock: when a stream with a matched
publisher and no message is subscribed to again, the doubling wait, and what resets it."""

from tyre_soil_ros.loop.hearing import HearingWatch, MAX_WAIT_S


def run(watch, publishers, t0, t1, step=0.5, heard=()):
    """Check every ``step`` s from t0 to t1 (inclusive); a message on each stream of
    ``heard`` before every check. Returns [(time, name)] of the streams due."""
    due, t = [], t0
    while t <= t1 + 1e-9:
        for name in heard:
            watch.streams[name].count += 1
        due += [(t, name) for name in watch.check(t, publishers)]
        t += step
    return due


def test_a_matched_silent_stream_is_subscribed_again_after_the_wait_then_twice_as_long():
    watch = HearingWatch(5.0)
    watch.add('sensors/wheel')
    due = run(watch, {'sensors/wheel': 1}, 0.0, 40.0)
    # Silence starts at the first check (t = 0); due at 5, then 10 and 20 s later.
    assert due == [(5.0, 'sensors/wheel'), (15.0, 'sensors/wheel'), (35.0, 'sensors/wheel')]
    stream = watch.streams['sensors/wheel']
    assert stream.resubscriptions == 3 == watch.resubscriptions
    assert stream.last_wait_s == 20.0 and watch.last == 'sensors/wheel after 20 s'


def test_the_wait_stops_doubling_at_its_maximum():
    watch = HearingWatch(40.0)
    watch.add('a')
    due = [t for t, _ in run(watch, {'a': 1}, 0.0, 40.0 + 60.0 + 60.0 + 1.0, step=1.0)]
    assert due == [40.0, 100.0, 160.0]
    assert watch.streams['a'].last_wait_s == MAX_WAIT_S


def test_a_message_brings_the_wait_back_and_a_flowing_stream_is_never_due():
    watch = HearingWatch(2.0)
    watch.add('a')
    assert run(watch, {'a': 1}, 0.0, 30.0, heard=('a',)) == []
    assert [t for t, _ in run(watch, {'a': 1}, 30.5, 37.0)] == [32.5, 36.5]   # 2 s, then 4 s
    watch.streams['a'].count += 1                  # a message: back to 2 s
    assert [t for t, _ in run(watch, {'a': 1}, 37.5, 41.0)] == [40.0]


def test_no_matched_publisher_is_not_deafness():
    watch = HearingWatch(1.0)
    watch.add('a')
    assert run(watch, {'a': 0}, 0.0, 100.0) == []
    assert run(watch, {}, 100.5, 200.0) == []
    # A publisher appears and says nothing: its silence counts from its first check.
    assert [t for t, _ in run(watch, {'a': 1}, 200.5, 202.0)] == [201.5]


def test_zero_disables_and_a_new_wait_restarts_every_silence():
    watch = HearingWatch(0.0)
    watch.add('a')
    watch.add('b')
    assert run(watch, {'a': 1, 'b': 1}, 0.0, 100.0) == []
    watch.set_after(3.0)
    due = run(watch, {'a': 1, 'b': 2}, 100.5, 104.0)
    assert due == [(103.5, 'a'), (103.5, 'b')]
    watch.set_after(10.0)                        # both silences start again
    assert run(watch, {'a': 1, 'b': 1}, 104.5, 114.0) == []
    assert len(run(watch, {'a': 1, 'b': 1}, 114.5, 115.0)) == 2


def test_streams_are_independent_and_can_be_removed():
    watch = HearingWatch(1.0)
    watch.add('a')
    watch.add('b')
    due = run(watch, {'a': 1, 'b': 1}, 0.0, 1.0, heard=('b',))
    assert due == [(1.0, 'a')]
    watch.remove('a')
    watch.remove('missing')
    assert run(watch, {'a': 1, 'b': 1}, 1.5, 10.0, heard=('b',)) == []
