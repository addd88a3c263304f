"""When a node subscribes to one of its input streams again (ROS-free).

A DDS reader can be matched with a writer and still receive nothing. With Fast DDS 2.14
(ROS 2 Jazzy's middleware, the PyPI wheels) this happens to a subscriber that is killed and
started again while its publisher keeps running: in 1-5 % of such restarts at a load average
of 3-11 on two cores, over either transport (shared memory or UDPv4), and it lasted as long
as it was watched (30 s). A new subscription of the same topic in the same process was
matched and received within a second (``bench/bench_restart_hearing.py``; the figures and
what is known of the cause are in doc/robustness.md, "A restarted node that hears nothing").

:class:`HearingWatch` decides when to make that new subscription: a stream whose matched
publishers have sent nothing for ``after_s`` seconds is subscribed to again; if it stays
silent, again after twice that silence, and so on up to :data:`MAX_WAIT_S`; a message brings
the wait back to ``after_s``. Silence counts only while at least one publisher is matched: a
topic nobody publishes is not a deaf reader. A publisher that is matched and legitimately
quiet costs one new subscription per wait, which is harmless (the old one is destroyed).
"""

#: Longest silence between two new subscriptions of a stream (s): a publisher that is
#: matched and quiet for hours costs one new reader a minute.
MAX_WAIT_S = 60.0


class Stream:
    """One watched input: ``count`` is incremented by the node at every message."""

    __slots__ = ('name', 'count', 'resubscriptions', 'last_wait_s', '_seen', '_since', '_wait')

    def __init__(self, name):
        self.name = name
        self.count = 0
        self.resubscriptions = 0
        self.last_wait_s = 0.0    # the silence before the last new subscription
        self._seen = 0          # count at the last check
        self._since = None      # start of the current silence with a matched publisher
        self._wait = None       # silence that triggers the next new subscription


class HearingWatch:
    """The watched streams of a node and when each is to be subscribed to again.

    ``after_s`` <= 0 disables it. :meth:`check` is called periodically with a monotonic time
    in seconds, so the rule is tested without waiting.
    """

    def __init__(self, after_s):
        self.after_s = float(after_s)
        self.streams = {}
        self.resubscriptions = 0
        self.last = ''

    def add(self, name):
        """Watch the stream ``name``; returns its :class:`Stream`."""
        stream = self.streams[name] = Stream(name)
        return stream

    def remove(self, name):
        self.streams.pop(name, None)

    def set_after(self, after_s):
        """A new ``after_s``; every silence starts again."""
        self.after_s = float(after_s)
        for stream in self.streams.values():
            stream._since = stream._wait = None

    def check(self, now_s, publishers):
        """Names of the streams to subscribe to again now; ``publishers`` maps a stream's
        name to its number of matched publishers."""
        due = []
        for name, stream in self.streams.items():
            heard = stream.count != stream._seen
            stream._seen = stream.count
            if heard or self.after_s <= 0.0 or not publishers.get(name, 0):
                stream._since = stream._wait = None
                continue
            if stream._since is None:
                stream._since = now_s
                continue
            wait = stream._wait or self.after_s
            if now_s - stream._since >= wait:
                due.append(name)
                stream._since = now_s
                stream._wait = min(2.0 * wait, MAX_WAIT_S)
                stream.resubscriptions += 1
                stream.last_wait_s = wait
                self.resubscriptions += 1
                self.last = f'{name} after {wait:g} s'
        return due
