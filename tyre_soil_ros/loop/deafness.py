"""When a node that receives nothing from its peers gives up its process (ROS-free).

With Fast DDS 2.14 (ROS 2 Jazzy's middleware, the PyPI wheels), a process killed and started
again beside running publishers sometimes receives none of their data, on any topic, for as
long as it runs: its readers are matched (discovery works) but no sample arrives, not even
on the ROS graph's own topic (``ros_discovery_info``), so the ROS graph of that process never
lists the publishers its readers are matched with. Measured with
``bench/bench_restart_hearing.py`` (doc/robustness.md, "A restarted node that hears
nothing"): about 45 of 1 900 restarts at load averages of 3-11 on two cores in one hour, none
of 1 100 at similar loads in the next; a new subscription in the same process does not cure
it, the next start of the process did after 27 of 28 deaf ones.

:class:`DeafWatch` tells when a node is in that state: a subscribed topic whose readers have
matched publishers that the ROS graph does not list, continuously for ``after_s`` seconds.
A running process whose graph is fed lists a publisher 1-4 ms after matching it (the
largest lag in 1 100 restarts on a loaded machine), and a publisher that is merely quiet
stays listed, so neither is taken for deafness. The node then exits with :data:`EXIT_DEAF`
for its supervisor (bringup, or the launch file's respawn) to start it again.
"""

#: Exit status of a deaf node: EX_TEMPFAIL of BSD's sysexits.h ("temporary failure ... the
#: user is invited to retry").
EXIT_DEAF = 75


class DeafWatch:
    """Topics matched with publishers the ROS graph does not list, and since when.

    :meth:`check` is called periodically with a monotonic time in seconds and, per
    subscribed topic, ``(matched publishers, publishers the graph lists)``; ``after_s`` <= 0
    disables it.
    """

    def __init__(self, after_s):
        self.after_s = float(after_s)
        self._since = {}

    def check(self, now_s, topics):
        """None, or why the node is deaf (a topic unheard for ``after_s``)."""
        for topic in list(self._since):
            if topic not in topics:
                del self._since[topic]
        for topic, (matched, listed) in sorted(topics.items()):
            if self.after_s <= 0.0 or matched <= 0 or listed > 0:
                self._since.pop(topic, None)
                continue
            since = self._since.setdefault(topic, now_s)
            if now_s - since >= self.after_s:
                return (f'{topic}: matched with {matched} publisher(s) for {now_s - since:.1f} s '
                        'that the ROS graph does not list: this process receives no data '
                        'from its peers (a DDS defect after restarts, doc/robustness.md)')
        return None
