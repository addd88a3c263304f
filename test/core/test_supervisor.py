"""bringup's supervision policy, with fake processes and a clock the test sets."""

from tyre_soil_ros.bringup import RestartPolicy, Supervisor


class FakeProcess:
    def __init__(self):
        self.returncode = None

    def poll(self):
        return self.returncode


class FakeLoop:
    def __init__(self, names):
        self.commands = {n: [n] for n in names}
        self.processes = {n: FakeProcess() for n in names}
        self.spawned = []

    def spawn(self, name):
        self.spawned.append(name)
        self.processes[name] = FakeProcess()
        return self.processes[name]

    def die(self, name, code=-9):
        self.processes[name].returncode = code


def test_a_dead_node_is_restarted_after_the_delay_and_counted():
    loop = FakeLoop(['simulator', 'estimator', 'controller'])
    sup = Supervisor(loop, RestartPolicy(delay_s=1.0, max_deaths=5, window_s=60.0))
    assert sup.poll(0.0) == []
    loop.die('estimator')
    messages = sup.poll(10.0)
    assert messages == ['estimator exited with -9; restarting it in 1 s']
    assert sup.poll(10.5) == [] and loop.spawned == []        # not before the delay
    assert sup.poll(11.0) == ['estimator restarted (restart 1)']
    assert loop.spawned == ['estimator']
    assert sup.restarts == {'simulator': 0, 'estimator': 1, 'controller': 0}
    assert sup.poll(12.0) == []                                # the new process is alive


def test_a_node_that_keeps_dying_is_given_up_and_the_others_keep_running():
    loop = FakeLoop(['simulator', 'estimator'])
    sup = Supervisor(loop, RestartPolicy(delay_s=0.5, max_deaths=5, window_s=60.0))
    t = 0.0
    for _ in range(4):
        loop.die('estimator', 1)
        sup.poll(t)
        sup.poll(t + 0.5)
        t += 10.0
    assert sup.restarts['estimator'] == 4 and not sup.given_up
    loop.die('estimator', 1)
    messages = sup.poll(t)                                     # the 5th death in 40 s
    assert sup.given_up == ['estimator']
    assert 'died 5 times in 60 s: giving up on it' in messages[0]
    assert sup.poll(t + 100.0) == [] and sup.restarts['estimator'] == 4
    assert loop.processes['simulator'].poll() is None          # never touched


def test_deaths_older_than_the_window_are_forgotten():
    loop = FakeLoop(['controller'])
    sup = Supervisor(loop, RestartPolicy(delay_s=0.0, max_deaths=2, window_s=60.0))
    loop.die('controller')
    sup.poll(0.0)
    loop.die('controller')
    sup.poll(61.0)                              # 61 s later: the first death has expired
    assert not sup.given_up and sup.restarts['controller'] == 2
    loop.die('controller')
    sup.poll(70.0)                              # two deaths within 60 s
    assert sup.given_up == ['controller']


def test_a_deaf_exit_is_named_and_restarted_like_any_death():
    loop = FakeLoop(['estimator'])
    sup = Supervisor(loop, RestartPolicy(delay_s=1.0, max_deaths=5, window_s=60.0))
    loop.die('estimator', 75)
    assert sup.poll(0.0) == ['estimator exited with 75 (deaf: it received nothing from its '
                             'peers); restarting it in 1 s']
    assert sup.poll(1.0) == ['estimator restarted (restart 1)']
