"""Does a subscriber killed and started again hear its running publisher? (doc/robustness.md)

    python bench/bench_restart_hearing.py [--restarts N] [--wait S] [--modes plain hearing]

One publisher process (``JointState`` on ``probe`` at ``--rate`` Hz, best effort, the
sensor QoS of the package's streams) runs throughout; a subscriber process is started,
given ``--wait`` seconds to receive a first message, then killed with SIGKILL after a random
0-0.5 s, and started again after a random 0-0.3 s, ``--restarts`` times. Mode ``plain``: a
bare ``create_subscription``; mode ``hearing``: the subscription made through the package's
:class:`tyre_soil_ros.hearing.Hearing` with ``resubscribe_after_s`` = ``--after``. The modes run
at the same time, each on its own ROS_DOMAIN_ID (BENCH_DOMAIN_BASE, default 80, + 40 + k), so
they share the machine's load. Each restart is one of: heard (a message within ``--wait``),
heard after a new subscription (hearing only), matched and deaf (its publisher matched, no
message), unmatched (neither). Prints a table and writes bench/results/restart_hearing.json.
The nodes use the environment's DDS settings (set FASTRTPS_DEFAULT_PROFILES_FILE to
config/fastdds_profile.xml for the loop's; FASTDDS_BUILTIN_TRANSPORTS=UDPv4 for UDP only).
A loaded machine makes deaf restarts likelier: run a CPU hog beside it to see them.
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
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from tyre_soil_ros.hearing import Hearing
    from tyre_soil_ros.interfaces import Topic
    rclpy.init()
    node = rclpy.create_node(f'probe_sub_{os.getpid()}')
    state = {'data': False, 'matched': False}

    def on_message(_msg):
        if not state['data']:
            state['data'] = True
            say('DATA')

    topic = Topic(TOPIC, JointState, qos_profile_sensor_data)
    if after_s > 0:
        class Told(Hearing):
            def check(self, now_s=None):
                due = super().check(now_s)
                if due:
                    say('RESUBSCRIBED')
                return due
        hearing = Told(node, after_s)
        subs = [hearing.subscribe(topic, on_message)]
        counts = lambda: hearing._subs[TOPIC][0].get_publisher_count()  # noqa: E731
    else:
        subs = [node.create_subscription(JointState, TOPIC, on_message,
                                         qos_profile_sensor_data)]
        counts = subs[0].get_publisher_count
    say('START')

    def watch():
        if not state['matched'] and counts() > 0:
            state['matched'] = True
            say('MATCHED')
    node.create_timer(0.01, watch)
    rclpy.spin(node)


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
                seen.setdefault(words[0], float(words[1]))
            except ValueError:
                pass                     # a middleware log line on stdout
    return seen


def restarts(mode, domain_id, args, rows):
    """Run one mode's restarts; append its row to ``rows``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    me = os.path.abspath(__file__)
    rng = random.Random(domain_id)
    pub = subprocess.Popen([sys.executable, me, '--role', 'pub', '--rate', str(args.rate)],
                           env=env, stdout=subprocess.PIPE, text=True)
    counts = dict(heard=0, resubscribed=0, deaf=0, unmatched=0)
    times = []
    try:
        read_events(pub, time.time() + 60.0, 'PUB')
        threading.Thread(target=lambda: [None for _ in pub.stdout], daemon=True).start()
        after = args.after if mode == 'hearing' else 0.0
        for _ in range(args.restarts):
            sub = subprocess.Popen([sys.executable, me, '--role', 'sub', '--after', str(after)],
                                   env=env, stdout=subprocess.PIPE, text=True,
                                   start_new_session=True)
            t0 = time.time()
            seen = read_events(sub, t0 + 60.0, 'START')
            seen.update(read_events(sub, time.time() + args.wait, 'DATA'))
            if 'DATA' in seen:
                times.append(seen['DATA'] - t0)
                counts['resubscribed' if 'RESUBSCRIBED' in seen else 'heard'] += 1
            else:
                counts['deaf' if 'MATCHED' in seen else 'unmatched'] += 1
            time.sleep(rng.uniform(0.0, 0.5))
            os.killpg(sub.pid, signal.SIGKILL)
            sub.wait()
            sub.stdout.close()
            time.sleep(rng.uniform(0.0, 0.3))
    finally:
        pub.kill()
        pub.wait()
    times.sort()

    def q(p):
        return times[min(len(times) - 1, int(p * len(times)))] if times else float('nan')
    rows.append(dict(mode=mode, domain_id=domain_id, restarts=args.restarts, **counts,
                     first_message_p50_s=q(0.5), first_message_p95_s=q(0.95),
                     first_message_max_s=times[-1] if times else float('nan'),
                     after_s=after, wait_s=args.wait))


COLUMNS = [('mode', 'mode'), ('restarts', 'restarts'), ('heard', 'heard'),
           ('resubscribed', 'heard after resubscribing'), ('deaf', 'matched, deaf'),
           ('unmatched', 'unmatched'), ('first_message_p50_s', 'first msg p50 s'),
           ('first_message_p95_s', 'p95 s'), ('first_message_max_s', 'max s')]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--role', choices=('pub', 'sub'), help=argparse.SUPPRESS)
    parser.add_argument('--restarts', type=int, default=100)
    parser.add_argument('--wait', type=float, default=20.0,
                        help='seconds a started subscriber has for its first message')
    parser.add_argument('--after', type=float, default=5.0,
                        help='resubscribe_after_s of the hearing mode')
    parser.add_argument('--rate', type=float, default=200.0, help='publication rate (Hz)')
    parser.add_argument('--modes', nargs='+', default=['plain', 'hearing'],
                        choices=('plain', 'hearing'))
    args = parser.parse_args(argv)
    if args.role == 'pub':
        return role_pub(args.rate)
    if args.role == 'sub':
        return role_sub(args.after)
    rows = []
    threads = [threading.Thread(target=restarts, args=(mode, DOMAIN_BASE + k, args, rows))
               for k, mode in enumerate(args.modes)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rows.sort(key=lambda r: args.modes.index(r['mode']))
    load = os.getloadavg()
    print(table(rows, COLUMNS, title=f'Restarted subscriber, first message within {args.wait:g} s '
                f'(load {load[0]:.1f} at the end, {load[2]:.1f} over 15 min)'))
    path = write_result('restart_hearing', rows, columns=COLUMNS, load_avg=list(load),
                        transports=os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', 'default'),
                        profile=os.path.basename(
                            os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '')) or 'none')
    print(f'wrote {path}')


if __name__ == '__main__':
    raise SystemExit(main())
