"""The planner drives the real simulator's CTIS over DDS to the optimum of the true soil.

The simulator runs the pressure plant with pressure actuation on lete_sand (an interior
optimum: the setpoint depends on both Bekker k and n, not only on a limit); a Peer publishes
the vehicle speed and the Bekker k, n of the plant's true soil (the estimator's
estimate/bekker_k and estimate/bekker_n are not on main yet). The planner's steady setpoint
and the plant's steady pressure (ground truth) must be within 5 % of
``core.mobility.optimise`` of the true soil; then a speed-up re-inflates at once.

Time: 276 -> 150.6 kPa at 10 kPa/s is 12.6 s of ramp, and the CTIS (5 s lag, 10 kPa/s) is
within 2 % of its setpoint (the steady test; 5 % is asserted) about 15 s after the ramp; with
start-up (about 3 s) that is about 31 s after the start (measured: 27 s to 5 %). The bound is
120 s (a busy 2-core machine slows the 1 kHz simulator below real time).
"""

import time

import numpy as np
import pytest

from ros_helpers import config_file, NodeProcess, Peer, REACT_TIMEOUT_S, START_TIMEOUT_S
from tyre_soil_ros import conversions as conv
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.mobility import MobilityModel, optimise, SpeedTable
from tyre_soil_ros.core.params import FEDA
from tyre_soil_ros.core.profiles import load_profiles

# Start-up (START_TIMEOUT_S, ros_helpers: from measured start-up), 60 s to settle, the
# speed-up (REACT_TIMEOUT_S), and margin.
SETTLE_TIMEOUT_S = START_TIMEOUT_S + 60.0
pytestmark = [pytest.mark.ros, pytest.mark.timeout(SETTLE_TIMEOUT_S + 3 * REACT_TIMEOUT_S)]

F = 16_929.0
SOIL = 'lete_sand'
SPEED_KMH = 30.0
MARGIN_KMH = 5.0                 # the planner's default speed_margin_kmh
PRED = {name: i for i, name in enumerate(itf.PLANNER_PREDICTION_NAMES)}


def test_planner_settles_the_plant_at_the_optimum_of_the_true_soil(domain_id, tmp_path):
    soil = load_profiles()[SOIL]
    k_true = soil.modulus(FEDA.width_m)
    optimum = optimise(soil, F, SPEED_KMH + MARGIN_KMH, 276.0, MobilityModel())
    assert optimum.interior
    p_opt = optimum.optimal_pressure_kpa                    # 150.6 kPa
    sim_args = ['--ros-args', '--params-file', config_file('simulator.yaml'),
                '-p', 'plant:=pressure', '-p', 'actuation:=pressure',
                '-p', f'soil_profile:={SOIL}', '-p', 'load_scenario:=constant',
                '-p', f'load_n:={F}']
    plan_args = ['--ros-args', '--params-file', config_file('planner.yaml')]
    with NodeProcess('simulator', sim_args, domain_id, log_path=tmp_path / 'sim.log') as sim, \
            NodeProcess('planner', plan_args, domain_id,
                        log_path=tmp_path / 'planner.log') as planner, \
            Peer(domain_id) as peer:
        n = peer.node
        speed = itf.publisher(n, itf.SPEED_SENSOR)
        bekker_k = itf.publisher(n, itf.ESTIMATE_BEKKER_K)
        bekker_n = itf.publisher(n, itf.ESTIMATE_BEKKER_N)
        prediction = peer.collect(*itf.PLANNER_PREDICTION)
        truth = peer.collect(*itf.TRUTH_PRESSURE)
        commands = peer.collect(*itf.PRESSURE_COMMAND)
        state = {'speed_kmh': SPEED_KMH, 'tick': 0}

        def publish():
            stamp = conv.ns_to_stamp(n.get_clock().now().nanoseconds)
            speed.publish(conv.make_speed(stamp, 'wheel', state['speed_kmh'] / 3.6))
            if state['tick'] % 4 == 0:                       # 5 Hz, like a slow estimate
                bekker_k.publish(conv.make_scalar(stamp, 'wheel', k_true, 0.02 * k_true))
                bekker_n.publish(conv.make_scalar(stamp, 'wheel', soil.n, 0.01, True))
            state['tick'] += 1

        def run_until(predicate, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                assert sim.alive() and planner.alive(), f'a node died; logs in {tmp_path}'
                publish()
                peer.spin_for(0.05)
                if predicate():
                    return time.monotonic() - (deadline - timeout)
            return None

        def steady():
            if len(prediction) < 20 or len(truth) < 200:
                return False
            setpoints = [m.position[PRED['setpoint']] / 1e3 for m in prediction[-20:]]
            plant = [m.fluid_pressure / 1e3 for m in truth[-200:]]      # the last 2 s
            return (max(abs(s / p_opt - 1.0) for s in setpoints) < 0.005
                    and max(abs(p / p_opt - 1.0) for p in plant) < 0.02)

        # Start-up, then the CTIS from 276 to ~151 kPa at 10 kPa/s (13 s) and settling.
        took = run_until(steady, SETTLE_TIMEOUT_S)
        assert took is not None, (f'not steady within {SETTLE_TIMEOUT_S:.0f} s: setpoint '
                                  f'{prediction[-1].position[PRED["setpoint"]] / 1e3 if prediction else None} '  # noqa: E501
                                  f'kPa, plant {truth[-1].fluid_pressure / 1e3 if truth else None} '  # noqa: E501
                                  f'kPa, optimum {p_opt:.1f} kPa; logs in {tmp_path}')
        run_until(lambda: False, 3.0)                        # 3 s of steady state
        setpoint = np.array([m.position[PRED['setpoint']] for m in prediction[-30:]]) / 1e3
        target = np.array([m.position[PRED['target']] for m in prediction[-30:]]) / 1e3
        plant = np.array([m.fluid_pressure for m in truth[-300:]]) / 1e3
        binding = {itf.PLANNER_CONSTRAINTS[int(m.position[PRED['binding']])]
                   for m in prediction[-30:]}
        print(f'\nsteady after {took:.1f} s: optimum {p_opt:.2f} kPa; setpoint mean '
              f'{setpoint.mean():.2f} kPa (max error {np.max(np.abs(setpoint / p_opt - 1)):.2%}); '  # noqa: E501
              f'plant mean {plant.mean():.2f} kPa (max error '
              f'{np.max(np.abs(plant / p_opt - 1)):.2%})')
        assert binding == {'none'}
        # The target is optimise() with the measured load (noise 50 N) and pressure.
        assert np.max(np.abs(target / p_opt - 1.0)) < 0.05
        assert np.max(np.abs(setpoint / p_opt - 1.0)) < 0.05
        assert np.max(np.abs(plant / p_opt - 1.0)) < 0.05
        assert all(m.fluid_pressure >= 100e3 for m in commands)

        # Speed-up to 60 km/h: p_min(65 km/h) = 276 kPa is commanded at once from the steady
        # setpoint, not at 10 kPa/s (judged on the commands' stamps, not on the wall time the
        # Peer waited for them: the rise is more than five times the rate limit).
        state['speed_kmh'] = 60.0
        start = len(commands)
        p_min = SpeedTable().min_pressure_kpa(60.0, F)

        def high():
            return next((i for i in range(max(start, 1), len(commands))
                         if commands[i].fluid_pressure / 1e3 >= p_min * (1 - 0.01)), None)
        assert run_until(lambda: high() is not None, REACT_TIMEOUT_S) is not None, \
            f'p_min {p_min:.0f} kPa not commanded; logs in {tmp_path}'
        after = commands[high()]
        before = next(m for m in reversed(commands[:high()])
                      if m.fluid_pressure / 1e3 <= p_opt * 1.05)     # the last steady one
        dt = (conv.stamp_to_ns(after.header.stamp) - conv.stamp_to_ns(before.header.stamp)) / 1e9
        rise_kpa = (after.fluid_pressure - before.fluid_pressure) / 1e3
        print(f'speed-up: {rise_kpa:.1f} kPa in {dt:.3f} s of command stamps')
        assert rise_kpa > 100.0 and rise_kpa > 5 * 10.0 * dt, (rise_kpa, dt)


def test_bringup_runs_the_planner_or_the_controller_never_both():
    from tyre_soil_ros.bringup import loop_commands, main
    assert list(loop_commands(mode='optimal')) == ['simulator', 'estimator', 'planner']
    assert list(loop_commands(mode='paper')) == ['simulator', 'estimator', 'controller']
    assert list(loop_commands(mode='optimal', actuation='none')) == ['simulator', 'estimator']
    planner = loop_commands(mode='optimal')['planner']
    assert planner[0].endswith('planner') and any(a.endswith('planner.yaml') for a in planner)
    with pytest.raises(ValueError, match="mode 'optimal' commands the tyre pressure"):
        loop_commands(mode='optimal', actuation='force')
    assert main(['--mode', 'optimal', '--actuation', 'force']) == 2
