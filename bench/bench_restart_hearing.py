"""Does a subscriber killed and started again hear its running publisher? (doc/robustness.md)

    python bench/bench_restart_hearing.py [--restarts N | --duration S] [--wait S]
        [--modes plain exit] [--transports localhost udp] [--copies K] [--rate HZ] [--freeze S]

One publisher process (``JointState`` on ``probe`` at ``--rate`` Hz, best effort, the
sensor QoS of the package's streams) runs throughout; a subscriber process is started,
given ``--wait`` seconds from its start to receive a first message, then killed with SIGKILL
after a random 0-0.5 s (first stopped with SIGSTOP for ``--freeze`` s, if given: it then
stops reading while the publisher sends to it), and started again after a random 0-0.3 s,
``--restarts`` times (or until ``--duration`` s have passed). It prints when its reader is
matched (MATCHED), when its ROS graph lists the publisher (IN_GRAPH) and its first message
(DATA). Mode ``plain``: nothing more. Mode ``exit``: the package's deafness exit watches it
(``node_main.watch_deafness``, ``deaf_exit_s`` = ``--after``) and a subscriber that exits
deaf is started again at once, as a supervisor would.

Transports (``--transports``; every mode runs over each): ``localhost`` =
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` with the loop's profile
(config/fastdds_profile.xml, or the environment's FASTRTPS_DEFAULT_PROFILES_FILE): rmw_fastrtps
then gives every participant shared memory + UDPv4 itself, whatever the profile or
FASTDDS_BUILTIN_TRANSPORTS say. ``udp`` = ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` with
config/fastdds_udp_profile.xml: UDPv4 on 127.0.0.1 only, no shared memory (rmw_fastrtps
leaves the transports to the profile under SYSTEM_DEFAULT). Each restarted subscriber's
/proc/PID/maps is read before it is killed and its /dev/shm/fastrtps_* mappings counted: the
row's "shm maps" min/max proves which transport ran (0 = none). The runs (mode x transport x
``--copies``) go at the same time, each on its own ROS_DOMAIN_ID (BENCH_DOMAIN_BASE, default
80, + 40 + k, k < 10), so they share the machine's load.

Each restart is one of: heard (a message within ``--wait``), heard after deaf exits, matched
and deaf (matched, no message; "of them listed": those whose graph did list the publisher,
which the exit cannot see), or unmatched. "graph lag max": the longest time from matched to
listed among heard restarts (the margin of ``deaf_exit_s``). Every deaf or unmatched restart is
printed to stderr. Prints a table and writes bench/results/<--result>.json (default
restart_hearing) with the command, start time and duration. A loaded machine makes deaf
restarts likelier: run a CPU hog beside it to see them.
"""

import argparse
import os
import random
import select
import signal
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import REPO, table, write_result  # noqa: E402

DOMAIN_BASE = int(os.environ.get('BENCH_DOMAIN_BASE', '80')) + 40
TOPIC = 'probe'
LOOP_PROFILE = os.path.join(REPO, 'config', 'fastdds_profile.xml')
UDP_PROFILE = os.path.join(REPO, 'config', 'fastdds_udp_profile.xml')
#: Events whose last occurrence is kept (the rest: their first).
LAST_EVENTS = ('ALIVE',)


def say(word):
    print(f'{word} {time.time():.3f}', flush=True)


def role_pub(rate_hz):
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node(f'probe_pub_{os.getpid()}')
    pub = node.create_publisher(JointState, TOPIC, qos_profile_sensor_data)
    msg = JointState(name=['wheel'], position=[0.0])

    def tick():
        msg.position[0] = time.time()
        pub.publish(msg)
    node.create_timer(1.0 / rate_hz, tick)
    say('PUB')
    rclpy.spin(node)


def role_sub(after_s):
    """A subscriber; with ``after_s`` > 0 the package's deafness exit watches it
    (node_main.watch_deafness) and it exits with EXIT_DEAF when deaf."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from tyre_soil_ros import node_main
    rclpy.init()
    node = rclpy.create_node(f'probe_sub_{os.getpid()}')
    state = {'data': False, 'matched': False, 'graph': False}

    def on_message(_msg):
        if not state['data']:
            state['data'] = True
            say('DATA')

    sub = node.create_subscription(JointState, TOPIC, on_message, qos_profile_sensor_data)
    say('START')

    alive = [0.0]

    def watch():
        if time.time() - alive[0] >= 1.0:
            alive[0] = time.time()
            say('ALIVE')
        for key, now, word in (('matched', sub.get_publisher_count() > 0, 'MATCHED'),
                               ('graph', node.count_publishers(TOPIC) > 0, 'IN_GRAPH')):
            if now != state[key]:
                state[key] = now
                say(word if now else 'NOT_' + word)
    node.create_timer(0.01, watch)
    stop = []
    if after_s > 0:
        node.declare_parameter(node_main.DEAF_PARAM, after_s)
        node_main.watch_deafness(node, stop)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    say('EXIT')
    return node_main.EXIT_DEAF


def read_events(proc, deadline, until):
    """{event: time} of the lines ``proc`` prints until ``until`` or ``deadline``."""
    seen = {}
    while time.time() < deadline and until not in seen:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.time()))
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        words = line.split()
        if len(words) == 2 and words[0].isupper():
            try:
                if words[0] in LAST_EVENTS:
                    seen[words[0]] = float(words[1])
                else:
                    seen.setdefault(words[0], float(words[1]))
            except ValueError:
                pass                     # a middleware log line on stdout
    return seen


def start_sub(me, env, after):
    return subprocess.Popen([sys.executable, me, '--role', 'sub', '--after', str(after)],
                            env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)


def freeze(sub, seconds):
    """SIGSTOP the subscriber for ``seconds`` (it stops reading; the publisher goes on
    sending to it) before it is killed."""
    try:
        os.killpg(sub.pid, signal.SIGSTOP)
    except ProcessLookupError:
        return
    time.sleep(seconds)


def stop_sub(sub):
    try:
        os.killpg(sub.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    sub.wait()
    sub.stdout.close()


def transport_env(transport):
    """The DDS settings of a ``--transports`` choice (see the module's docstring)."""
    if transport == 'udp':
        return dict(ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT',
                    FASTRTPS_DEFAULT_PROFILES_FILE=UDP_PROFILE)
    return dict(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                FASTRTPS_DEFAULT_PROFILES_FILE=os.environ.get(
                    'FASTRTPS_DEFAULT_PROFILES_FILE') or LOOP_PROFILE)


def shm_mappings(pid):
    """How many of the process's memory mappings are Fast DDS shared-memory files
    (/dev/shm/fastrtps_*): > 0 when it uses the shared-memory transport; None if unread."""
    try:
        with open(f'/proc/{pid}/maps', encoding='utf-8') as stream:
            return sum('/dev/shm/fastrtps_' in line for line in stream)
    except OSError:
        return None


def restarts(mode, transport, domain_id, args, rows):
    """Run one mode's restarts over ``transport``; append its row to ``rows``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), **transport_env(transport),
               PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    me = os.path.abspath(__file__)
    rng = random.Random(domain_id)
    pub = subprocess.Popen([sys.executable, me, '--role', 'pub', '--rate', str(args.rate)],
                           env=env, stdout=subprocess.PIPE, text=True)
    counts = dict(heard=0, heard_after_exit=0, deaf=0, unmatched=0, exits=0,
                  deaf_listed=0)
    times, graph_lags, shm = [], [], []
    after = args.after if mode == 'exit' else 0.0
    done = 0
    stop_at = time.time() + args.duration if args.duration else float('inf')
    try:
        read_events(pub, time.time() + 60.0, 'PUB')
        # The publisher's output is read (and dropped) so that its pipe never fills.
        threading.Thread(target=pub.stdout.read, daemon=True).start()
        for i in range(args.restarts):
            if time.time() >= stop_at:
                break
            done += 1
            t0 = time.time()
            exits = 0
            while True:
                sub = start_sub(me, env, after)
                seen = read_events(sub, time.time() + 60.0, 'START')
                seen.update(read_events(sub, t0 + args.wait, 'DATA'))
                if 'DATA' in seen and 'IN_GRAPH' not in seen:
                    seen.update(read_events(sub, time.time() + 2.0, 'IN_GRAPH'))
                if 'EXIT' in seen and 'DATA' not in seen and time.time() < t0 + args.wait:
                    exits += 1               # deaf: started again at once, as a supervisor
                    stop_sub(sub)
                    continue
                break
            shm.append(shm_mappings(sub.pid))
            counts['exits'] += exits
            if 'DATA' in seen:
                times.append(seen['DATA'] - t0)
                counts['heard_after_exit' if exits else 'heard'] += 1
                if 'MATCHED' in seen and 'IN_GRAPH' in seen:
                    graph_lags.append(seen['IN_GRAPH'] - seen['MATCHED'])
            else:
                kind = 'deaf' if 'MATCHED' in seen else 'unmatched'
                counts[kind] += 1
                counts['deaf_listed'] += kind == 'deaf' and 'IN_GRAPH' in seen
                order = sorted(seen.items(), key=lambda item: item[1])
                events = ', '.join(f'{k} {v - t0:.2f} s' for k, v in order)
                print(f'{mode}/{transport} domain {domain_id} restart {i}: {kind} after '
                      f'{exits} exits ({events})', file=sys.stderr, flush=True)
                if args.backtrace:
                    trace = subprocess.run(['gdb', '-p', str(sub.pid), '-batch', '-ex',
                                            'thread apply all bt'], capture_output=True,
                                           text=True, timeout=120)
                    path = os.path.join(args.backtrace, f'{mode}_{domain_id}_{i}.txt')
                    with open(path, 'w', encoding='utf-8') as stream:
                        stream.write(trace.stdout + trace.stderr)
            time.sleep(rng.uniform(0.0, 0.5))
            if args.freeze > 0:
                freeze(sub, args.freeze)
            stop_sub(sub)
            time.sleep(rng.uniform(0.0, 0.3))
    finally:
        pub.kill()
        pub.wait()
    times.sort()

    def q(p):
        return times[min(len(times) - 1, int(p * len(times)))] if times else float('nan')
    read = [n for n in shm if n is not None]
    rows.append(dict(mode=mode, transport=transport, domain_id=domain_id,
                     restarts=done, **counts,
                     first_message_p50_s=q(0.5), first_message_p95_s=q(0.95),
                     first_message_max_s=times[-1] if times else float('nan'),
                     graph_lag_max_s=max(graph_lags) if graph_lags else float('nan'),
                     shm_maps_min=min(read) if read else None,
                     shm_maps_max=max(read) if read else None,
                     shm_maps_read=len(read), rate_hz=args.rate, freeze_s=args.freeze,
                     after_s=after, wait_s=args.wait))


COLUMNS = [('mode', 'mode'), ('transport', 'transport'), ('shm_maps_min', 'shm maps min'),
           ('shm_maps_max', 'max'), ('domain_id', 'domain'), ('restarts', 'restarts'),
           ('heard', 'heard'),
           ('heard_after_exit', 'heard after deaf exits'), ('exits', 'deaf exits'),
           ('deaf', 'matched, deaf'), ('deaf_listed', 'of them listed'),
           ('unmatched', 'unmatched'), ('first_message_p50_s', 'first msg p50 s'),
           ('first_message_p95_s', 'p95 s'), ('first_message_max_s', 'max s'),
           ('graph_lag_max_s', 'graph lag max s')]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--role', choices=('pub', 'sub'), help=argparse.SUPPRESS)
    parser.add_argument('--restarts', type=int, default=100)
    parser.add_argument('--wait', type=float, default=20.0,
                        help='seconds a started subscriber has for its first message')
    parser.add_argument('--after', type=float, default=10.0,
                        help='deaf_exit_s of the exit mode')
    parser.add_argument('--rate', type=float, default=200.0, help='publication rate (Hz)')
    parser.add_argument('--modes', nargs='+', default=['plain', 'exit'],
                        choices=('plain', 'exit'))
    parser.add_argument('--transports', nargs='+', default=['localhost'],
                        choices=('localhost', 'udp'), help='every mode runs over each')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='seconds after which no restart begins (0: --restarts decides)')
    parser.add_argument('--freeze', type=float, default=0.0,
                        help='seconds a subscriber is stopped (SIGSTOP) before it is killed')
    parser.add_argument('--copies', type=int, default=1,
                        help='runs of every mode and transport at the same time')
    parser.add_argument('--result', default='restart_hearing',
                        help='name of the bench/results/<name>.json written')
    parser.add_argument('--backtrace', metavar='DIR', help='write gdb backtraces of the '
                        "threads of every subscriber that heard nothing to DIR")
    args = parser.parse_args(argv)
    if args.role == 'pub':
        return role_pub(args.rate)
    if args.role == 'sub':
        return role_sub(args.after)
    rows = []
    t_start = time.time()
    started = time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(t_start))
    runs = [(mode, transport) for _ in range(args.copies) for mode in args.modes
            for transport in args.transports]
    threads = [threading.Thread(target=restarts, args=(mode, transport, DOMAIN_BASE + k, args,
                                                       rows))
               for k, (mode, transport) in enumerate(runs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rows.sort(key=lambda r: (args.modes.index(r['mode']), args.transports.index(r['transport']),
                             r['domain_id']))
    load = os.getloadavg()
    print(table(rows, COLUMNS, title=f'Restarted subscriber, first message within {args.wait:g} s '
                f'(load {load[0]:.1f} at the end, {load[2]:.1f} over 15 min)'))
    path = write_result(args.result, rows, columns=COLUMNS, load_avg=list(load),
                        started_utc=started, duration_s=time.time() - t_start,
                        command=' '.join(['bench/bench_restart_hearing.py'] + sys.argv[1:]),
                        transports={t: {k: os.path.basename(v) for k, v in
                                        transport_env(t).items()} for t in args.transports})
    print(f'wrote {path}')


if __name__ == '__main__':
    raise SystemExit(main())
