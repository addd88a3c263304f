"""CPU cost of the estimator per measurement stamp, in-process, by layer (issue 16).

    python bench/estimator_cost.py LAYER [--stamps N] [--batches B] [--rate HZ]

Run by bench_ros_loop.py once per layer, each in a fresh process (PYTHONPATH chooses the
source tree, so the same script measures an older tree for a before/after). A 1 kHz stream
of the core plant (paper_loose_sand, load 16 929 N, the simulator's noise) is fed stamp by
stamp, each stamp a wheel and a deflection measurement with velocity, a load and an actuator
force; the cost is this thread's CPU time (``time.thread_time``, so the preemption of a
shared machine is not counted) per stamp, the mean of each batch of N stamps, printed as one
JSON line with every batch mean (the caller takes the smallest: the least disturbed).

Layers: ``filter`` (SoilStiffnessEKF.predict + two updates), ``filter-in-turn`` (the same
with ``joint_updates`` off: the two updates one after the other, not stacked), ``front``
(EstimatorFrontEnd: stamp checks, input histories, lag history, outputs),
``front-python`` (the front end with the filter's predict and update stubbed: its own
Python around the filter), ``controller`` (the controller node's callbacks per stamp: load,
actuator force, an estimate pair answered), ``node`` (the EstimatorNode's subscription
callbacks called directly with ready messages, publishing to a matched
subscriber in another context; ``--rate``: its publish_rate_hz, when the tree has it; a raw
subscription's callback gets the serialized message, as rclpy hands it), ``filter-paced`` and
``node-paced`` (the same paced at 1 kHz: the thread sleeps until each stamp is due, as a node
on a 1 kHz stream waits for its next message, and the callbacks find the caches as the
machine left them; the thread's CPU per stamp, sleep excluded). Not included: rclpy's
executor (take, deserialise), measured all-in by the loop runs.
"""

import argparse
from functools import partial
import json
import os
import time

import numpy as np

NS = 1_000_000_000
LOAD_N = 16_929.0


def stream(n, seed=0):
    """n stamps of (wheel z, deflection z) at 1 kHz on the core plant."""
    from tyre_soil_ros.core.plant import Plant, PlantConfig
    from tyre_soil_ros.core.profiles import load_profiles
    plant = Plant(PlantConfig(soil=load_profiles()['paper_loose_sand']))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        plant.step(1e-3, LOAD_N, 0.0)
        x, r = plant.x, rng.normal
        out.append(([x[0] + r(0, 5e-4), x[3] + r(0, 0.01)],
                    [x[0] - x[1] + r(0, 5e-4), x[3] - x[4] + r(0, 0.01)],
                    LOAD_N + r(0, 50.0)))
    return out


#: The stamp period of the paced layers (s): a 1 kHz stream.
PACE_S = 1e-3


def batches(step, samples, batch, pace_s=0.0):
    """Thread CPU time per stamp (us) of each batch of ``batch`` stamps (``pace_s``: one
    stamp per pace_s of the monotonic clock, sleeping in between)."""
    means = []
    start = time.monotonic()
    for b in range(len(samples) // batch):
        t0 = time.thread_time()
        for k in range(b * batch, (b + 1) * batch):
            if pace_s:
                delay = start + k * pace_s - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
            step(k, samples[k])
        means.append((time.thread_time() - t0) / batch * 1e6)
    return means


def filter_layer(samples, batch, _rate, pace_s=0.0, joint=True):
    from tyre_soil_ros.core.estimator import EstimatorConfig, SoilStiffnessEKF
    from tyre_soil_ros.core.profiles import load_profiles
    f = SoilStiffnessEKF(EstimatorConfig(soil=load_profiles()['paper_loose_sand']))
    f.joint_updates = joint         # (an older tree's filter has no such switch: ignored)

    def step(_k, s):
        f.predict(1e-3, s[2], 0.0)
        f.update('wheel', s[0])
        f.update('deflection', s[1])
    return batches(step, samples, batch, pace_s)


def _front_end(changes):
    """The estimator's front end on the schema's defaults with ``changes`` (those the
    schema has: an older tree may lack one) and a clock the steps set."""
    from tyre_soil_ros.core.profiles import load_library
    from tyre_soil_ros.loop.estimator import EstimatorFrontEnd
    from tyre_soil_ros.schemas.estimator import SCHEMA
    now = [100 * NS]
    values = {p.name: p.default for p in SCHEMA}
    values.update((k, v) for k, v in changes.items() if k in values)
    front = EstimatorFrontEnd(values, load_library(()), lambda: now[0])
    return front, now


def _front_batches(front, now, samples, batch):
    """One 1 kHz stamp per sample: load, actuator force, wheel and deflection."""
    def step(k, s):
        t = now[0] = 100 * NS + k * 1_000_000
        front.on_load(t, s[2])
        front.on_force('actuator_force', t, 0.0)
        front.on_position('wheel', t, s[0])
        front.on_position('deflection', t, s[1])
    return batches(step, samples, batch)


def front_layer(samples, batch, _rate):
    front, now = _front_end({})
    return _front_batches(front, now, samples, batch)


def front_python_layer(samples, batch, rate):
    """The front end with the filter's predict and update replaced by no-ops returning the
    same result: what the front end costs around the filter (its Python only)."""
    front, now = _front_end({'publish_rate_hz': float(rate)})
    result = front.filter.update('wheel', samples[0][0])
    front.filter.predict = lambda *args, **kwargs: None
    front.filter.update = lambda *args, **kwargs: result
    return _front_batches(front, now, samples, batch)


def controller_layer(samples, batch, _rate):
    """The controller node's subscription callbacks per stamp (a load, an actuator force, a
    sinkage and a deflection estimate; what rclpy hands them: the serialized message on a raw
    subscription), each pair answered with its commands to a matched subscriber."""
    import rclpy
    from rclpy.serialization import serialize_message
    from tyre_soil_ros import conversions as conv
    from tyre_soil_ros import interfaces as itf
    from tyre_soil_ros.controller_node import ControllerNode
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    ctx, peer_ctx = rclpy.Context(), rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    rclpy.init(context=peer_ctx, domain_id=domain)
    node = ControllerNode(context=ctx)
    peer = rclpy.create_node('cost_peer', context=peer_ctx)
    for topic in (itf.FORCE_COMMAND, itf.PRESSURE_COMMAND, itf.CONTROLLER_STATE):
        itf.subscription(peer, topic, lambda _m: None)
    deadline = time.monotonic() + 10.0
    while node.count_subscribers(itf.PRESSURE_COMMAND.name) < 1 and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    callbacks = {}
    for sub in node.subscriptions:
        callbacks.setdefault(sub.topic_name.lstrip('/'), []).append(sub)
    t0 = time.time_ns()
    now = [t0]
    node.now_ns = lambda: now[0]                # the clock follows the stream's stamps
    node.on_pressure(conv.make_pressure(conv.ns_to_stamp(t0), 'wheel', 276e3))
    msgs = []
    for k, s in enumerate(samples):
        stamp = conv.ns_to_stamp(t0 + k * 1_000_000)
        row = []
        for topic, msg in ((itf.LOAD_SENSOR, conv.make_force(stamp, 'wheel', s[2])),
                           (itf.ACTUATOR_FORCE_SENSOR, conv.make_force(stamp, 'wheel', 0.0)),
                           (itf.ESTIMATE_SINKAGE, conv.make_scalar(stamp, 'wheel', 0.1, 1e-4)),
                           (itf.ESTIMATE_DEFLECTION, conv.make_scalar(stamp, 'wheel', 0.04,
                                                                      1e-4))):
            sub = callbacks[topic.name][0]
            row.append((sub.callback, serialize_message(msg) if getattr(sub, 'raw', False)
                        else msg))
        msgs.append(row)

    def step(k, _s):
        now[0] = t0 + k * 1_000_000
        for callback, msg in msgs[k]:
            callback(msg)
    out = batches(step, samples, batch)
    assert node.loop.updates >= len(samples) - 1, node.loop.rejections
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=ctx)
    rclpy.try_shutdown(context=peer_ctx)
    return out


def node_layer(samples, batch, rate, pace_s=0.0):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from tyre_soil_ros import conversions as conv
    from tyre_soil_ros import interfaces as itf
    from tyre_soil_ros.estimator_node import EstimatorNode
    from tyre_soil_ros.schemas.estimator import SCHEMA
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    names = {p.name for p in SCHEMA}
    # Always given (its default is not 0 everywhere): a tree without it publishes every stamp.
    over = [Parameter('publish_rate_hz', value=float(rate))] if (
        'publish_rate_hz' in names) else []
    node = EstimatorNode(context=ctx, parameter_overrides=over)
    peer_ctx = rclpy.Context()
    rclpy.init(context=peer_ctx, domain_id=domain)
    peer = rclpy.create_node('cost_peer', context=peer_ctx)
    for topic in (itf.ESTIMATE_SINKAGE, itf.ESTIMATE_DEFLECTION, itf.ESTIMATE_STIFFNESS,
                  itf.ESTIMATE_STATE, itf.ESTIMATE_INNOVATION):
        itf.subscription(peer, topic, lambda _m: None)
    deadline = time.monotonic() + 10.0
    while node.count_subscribers(itf.ESTIMATE_SINKAGE.name) < 1 and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    callbacks = {s.topic_name.lstrip('/'): s.callback for s in node.subscriptions}
    # A raw subscription's callback gets what rclpy hands it: the serialized message.
    raw = {s.topic_name.lstrip('/') for s in node.subscriptions if getattr(s, 'raw', False)}
    now = [100 * NS]
    node.front._clock = lambda: now[0]      # the node clock follows the stream's stamps
    msgs = []
    for k, s in enumerate(samples):
        stamp = conv.ns_to_stamp(100 * NS + k * 1_000_000)
        msgs.append(tuple(
            serialize_message(m) if topic.name in raw else m for topic, m in (
                (itf.LOAD_SENSOR, conv.make_force(stamp, 'wheel', s[2])),
                (itf.ACTUATOR_FORCE_SENSOR, conv.make_force(stamp, 'wheel', 0.0)),
                (itf.WHEEL_SENSOR, conv.make_joint_state(stamp, ['wheel'], s[0][:1], s[0][1:])),
                (itf.DEFLECTION_SENSOR, conv.make_joint_state(stamp, ['tyre_deflection'],
                                                              s[1][:1], s[1][1:])))))
    load, force = callbacks[itf.LOAD_SENSOR.name], callbacks[itf.ACTUATOR_FORCE_SENSOR.name]
    wheel, defl = callbacks[itf.WHEEL_SENSOR.name], callbacks[itf.DEFLECTION_SENSOR.name]

    def step(k, _s):
        now[0] = 100 * NS + k * 1_000_000
        m = msgs[k]
        load(m[0])
        force(m[1])
        wheel(m[2])
        defl(m[3])
    out = batches(step, samples, batch, pace_s)
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=ctx)
    rclpy.try_shutdown(context=peer_ctx)
    return out


def feed(n, domain):
    """The feeder process of the all-in layer: n stamps of the stream at 1 kHz (wheel,
    deflection, load, actuator force), each stamped with the system-clock time it is due (1 ms
    apart, as the simulator stamps them) and published then, once the estimator's
    subscriptions are matched; prints how many were sent."""
    import rclpy
    from tyre_soil_ros import conversions as conv
    from tyre_soil_ros import interfaces as itf
    rclpy.init(domain_id=domain)
    node = rclpy.create_node('cost_feeder')
    topics = (itf.WHEEL_SENSOR, itf.DEFLECTION_SENSOR, itf.LOAD_SENSOR,
              itf.ACTUATOR_FORCE_SENSOR)
    pubs = [itf.publisher(node, t) for t in topics]
    deadline = time.monotonic() + 20.0
    while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    samples = stream(n)
    stamp = conv.ns_to_stamp(0)
    msgs = (conv.make_joint_state(stamp, ['wheel'], [0.0], [0.0]),
            conv.make_joint_state(stamp, ['tyre_deflection'], [0.0], [0.0]),
            conv.make_force(stamp, 'wheel', 0.0), conv.make_force(stamp, 'wheel', 0.0))
    t0, t0_ns = time.monotonic(), time.time_ns()
    for k, s in enumerate(samples):
        delay = t0 + k * 1e-3 - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        stamp = conv.ns_to_stamp(t0_ns + k * 1_000_000)
        for msg in msgs:
            msg.header.stamp = stamp
        msgs[0].position, msgs[0].velocity = s[0][:1], s[0][1:]
        msgs[1].position, msgs[1].velocity = s[1][:1], s[1][1:]
        msgs[2].wrench.force.z = s[2]
        for pub, msg in zip(pubs, msgs):
            pub.publish(msg)
    time.sleep(0.3)
    print(json.dumps({'sent': n, 'seconds': time.monotonic() - t0}))
    node.destroy_node()
    rclpy.try_shutdown()


def allin_layer(samples, batch, rate):
    """The node spun by its own executor (node_main.spin), fed over DDS by a feeder process
    at 1 kHz: this process's CPU (every thread: DDS, executor, callbacks) per stamp taken,
    and the share of the position measurements taken."""
    import subprocess
    import sys
    import threading
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from tyre_soil_ros import node_main
    from tyre_soil_ros.estimator_node import EstimatorNode
    from tyre_soil_ros.schemas.estimator import SCHEMA
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    rclpy.init(domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    names = {p.name for p in SCHEMA}
    # Always given (its default is not 0 everywhere): a tree without it publishes every stamp.
    over = [Parameter('publish_rate_hz', value=float(rate))] if (
        'publish_rate_hz' in names) else []
    node = EstimatorNode(parameter_overrides=over)
    n = len(samples)
    feeder = subprocess.Popen([sys.executable, os.path.abspath(__file__), 'feed', '--stamps',
                               str(n), '--domain', str(domain)], stdout=subprocess.PIPE,
                              text=True)
    stop, marks = [], []
    front = node.front

    def watch():
        # CPU from the first 10 % of the stream to the end (discovery and warm-up excluded).
        while front.received['wheel'] < n // 10 and feeder.poll() is None:
            time.sleep(0.01)
        marks.append((sum(os.times()[:2]), front.received['wheel']
                      + front.received['deflection']))
        feeder.wait()
        marks.append((sum(os.times()[:2]), front.received['wheel']
                      + front.received['deflection']))
        stop.append(True)
    threading.Thread(target=watch, daemon=True).start()
    kind = node.get_parameter('executor').value if node.has_parameter('executor') else 'single'
    node_main.spin(node, kind, stop)
    out = json.loads(feeder.stdout.read().strip().splitlines()[-1])
    node.destroy_node()
    rclpy.try_shutdown()
    (c0, m0), (c1, m1) = marks
    taken = m1 - m0
    return [1e6 * (c1 - c0) / max(taken / 2, 1)], {
        'processed': taken / (2 * out['sent'] * 0.9), 'executor': kind}


LAYERS = {'filter': filter_layer, 'front': front_layer, 'front-python': front_python_layer,
          'node': node_layer, 'allin': allin_layer, 'controller': controller_layer,
          'filter-paced': partial(filter_layer, pace_s=PACE_S),
          'filter-in-turn': partial(filter_layer, joint=False),
          'node-paced': partial(node_layer, pace_s=PACE_S)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('layer', choices=sorted(LAYERS) + ['feed'])
    parser.add_argument('--domain', type=int, default=0, help='feed: ROS domain')
    parser.add_argument('--stamps', type=int, default=1000, help='stamps per batch')
    parser.add_argument('--batches', type=int, default=5)
    parser.add_argument('--rate', type=float, default=0.0, help='node publish_rate_hz')
    args = parser.parse_args(argv)
    if args.layer == 'feed':
        return feed(args.stamps, args.domain)
    if args.layer == 'allin':
        # One run of the whole stream (its first tenth is the warm-up).
        means, extra = allin_layer(stream(args.stamps * args.batches), 0, args.rate)
        print(json.dumps({'layer': args.layer, 'rate_hz': args.rate, 'us_per_stamp': means,
                          **extra}))
        return None
    # One batch of warm-up (caches, the first discretisations), not reported.
    samples = stream(args.stamps * (args.batches + 1))
    means = LAYERS[args.layer](samples, args.stamps, args.rate)[1:]
    print(json.dumps({'layer': args.layer, 'rate_hz': args.rate, 'us_per_stamp': means}))
    return None


if __name__ == '__main__':
    main()
