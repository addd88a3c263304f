"""The planner fed by the real estimator's Bekker estimate settles at the true soil's optimum.

Three processes over DDS, on simulated time (/clock): the simulator (pressure plant,
pressure actuation, ``paper_dense_sand``, 16 929 N, 10 km/h), the estimator with its shipped
configuration (it is not told the soil: its prior is its own nominal profile, loose sand,
n = 1.1) and the planner with its shipped configuration. Nothing else publishes: the
planner's k and n are the estimator's ``estimate/bekker_k`` and ``estimate/bekker_n``, and
the pressure change that lets the estimator identify n is the planner's own deflation.

**The tolerance, from the estimator's stated accuracy.** doc/estimator.md states that after
one pressure change the predicted steady sinkage at 100-700 kPa is within 10 % of the
plant's. The set of Bekker laws that meet that statement, {(k, n): |z(p; k, n) / z(p; k0, n0)
- 1| <= 0.1 for p in [100, 700] kPa} with z the planner's own prediction chain
(``MobilityModel.curve``: patch at p, then z = (q / k)^(1/n)), is, for each n, an interval of
ln k: ln z = (ln q - ln k) / n must stay within [ln 0.9, ln 1.1] of the true ln z0 at every
pressure. ``core.mobility.optimum_interval`` sweeps n and that interval of k and takes the
smallest and the largest optimum ``core.mobility.optimise`` gives on them: any estimate as
accurate as stated puts the optimum there. On dense sand at 10 km/h (decision speed 15 km/h)
the true optimum is interior, 150.6 kPa, and the interval is about 138.9-172.1 kPa (-7.8 % /
+14.2 %: R(p) is flat near an interior optimum, so 10 % in sinkage moves it by more than
10 %). The test asserts the planner's steady setpoint inside it, and the planner's predicted
sinkage at the measured pressure within 10 % of the plant's true sinkage (the statement
itself, at the one pressure where the plant can be read).

Measured (two runs, load average 12-14): steady at 33.4 and 35.0 s of simulated time, the
setpoint 153.9 kPa both times against the true 150.6 kPa (+2.1 %), the estimate n = 0.823
and 0.821 (true 0.79, stated sigma 0.038 and 0.035), k 17 % and 16 % high, the predicted
sinkage at the measured pressure within 0.3 % of the plant's. With n held at the nominal
until identified (the fit without its prior): 144.1, 146.2 and 151.6 kPa in three runs,
steady at 39-72 s.

Time: the planner deflates from 276 kPa at 10 kPa/s and the CTIS lags by 5 s; the estimator's
n leaves the nominal once its samples span 30 kPa and moves with each sample (the fit's
posterior, ``core/soil_fit.py``), each better n moving the target again, so steady comes
about 35-40 s of simulated time after the start. The bound is 240 s of wall time (the 1 kHz
simulator runs below real time on a busy 2-core machine).
"""

import time

import numpy as np
import pytest

from ros_helpers import config_file, NodeProcess, Peer
from tyre_soil_ros import interfaces as itf
from tyre_soil_ros.core.mobility import optimise
from tyre_soil_ros.core.mobility import optimum_interval as mobility_interval
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.schemas import planner as planner_schema

pytestmark = [pytest.mark.ros, pytest.mark.timeout(420)]

F = 16_929.0
SOIL = 'paper_dense_sand'
SPEED_KMH = 10.0
#: The estimator's stated accuracy of the predicted steady sinkage (doc/estimator.md).
SINKAGE_ACCURACY = 0.10
PRED = {name: i for i, name in enumerate(itf.PLANNER_PREDICTION_NAMES)}
#: Steady: over the last STEADY_S of simulated time the setpoint moved less than
#: STEADY_KPA and the plant's pressure is within 2 % of it (the CTIS lag's tail).
STEADY_S = 5.0
STEADY_KPA = 0.5


def planner_model():
    return planner_schema.build_model({p.name: p.default for p in planner_schema.SCHEMA})


def decision_speed_kmh():
    margin = next(p.default for p in planner_schema.SCHEMA if p.name == 'speed_margin_kmh')
    return SPEED_KMH + margin


def optimum_interval(soil, model, accuracy=SINKAGE_ACCURACY, n_points=201):
    """core.mobility.optimum_interval at the test's load and decision speed."""
    return mobility_interval(soil, F, decision_speed_kmh(), model, accuracy, n_points)


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_planner_on_the_estimators_bekker_topics_settles_at_the_true_optimum(domain_id,
                                                                             tmp_path):
    soil, model = load_profiles()[SOIL], planner_model()
    truth_optimum = optimise(soil, F, decision_speed_kmh(), 276.0, model)
    assert truth_optimum.interior                      # depends on k and n, not on a limit
    p_opt = truth_optimum.optimal_pressure_kpa
    low, high = optimum_interval(soil, model)
    assert low < p_opt < high
    sim_time = ['-p', 'use_sim_time:=true']
    sim_args = ['--ros-args', '--params-file', config_file('simulator.yaml'),
                '-p', 'plant:=pressure', '-p', 'actuation:=pressure',
                '-p', f'soil_profile:={SOIL}', '-p', 'load_scenario:=constant',
                '-p', f'load_n:={F}', '-p', 'publish_clock:=true',
                '-p', 'speed_scenario:=constant', '-p', f'speed_mps:={SPEED_KMH / 3.6}']
    est_args = ['--ros-args', '--params-file', config_file('estimator.yaml'), *sim_time]
    plan_args = ['--ros-args', '--params-file', config_file('planner.yaml'), *sim_time]
    with NodeProcess('simulator', sim_args, domain_id, log_path=tmp_path / 'sim.log') as sim, \
            NodeProcess('estimator', est_args, domain_id,
                        log_path=tmp_path / 'estimator.log') as est, \
            NodeProcess('planner', plan_args, domain_id,
                        log_path=tmp_path / 'planner.log') as planner, \
            Peer(domain_id) as peer:
        prediction = peer.collect(*itf.PLANNER_PREDICTION)
        truth_p = peer.collect(*itf.TRUTH_PRESSURE)
        truth_z = peer.collect(*itf.TRUTH_SINKAGE)
        bekker_n = peer.collect(*itf.ESTIMATE_BEKKER_N)
        bekker_k = peer.collect(*itf.ESTIMATE_BEKKER_K)

        def window(messages, value, seconds, rate_hz=100.0):
            """(stamps, values) of the messages of the last ``seconds`` of simulated time
            (looked for among the last 2 x rate x seconds messages)."""
            tail = messages[-int(2 * rate_hz * seconds):]
            if not tail:
                return np.array([]), np.array([])
            t = np.array([_stamp(m) for m in tail])
            keep = [i for i in range(t.size) if t[i] >= t[-1] - seconds]
            return t[keep], np.array([value(tail[i]) for i in keep])

        def setpoints(seconds=STEADY_S):
            return window(prediction, lambda m: m.position[PRED['setpoint']] / 1e3, seconds)

        def steady():
            t, s = setpoints()
            _, plant = window(truth_p, lambda m: m.fluid_pressure / 1e3, STEADY_S)
            return (t.size > 20 and t[-1] - t[0] > STEADY_S - 0.5 and bekker_n
                    and bekker_n[-1].vector.z > 0.5 and prediction[-1].position[
                        PRED['soil_estimated']] > 0.5
                    and np.ptp(s) < STEADY_KPA and plant.size
                    and np.max(np.abs(plant / s[-1] - 1.0)) < 0.02)

        deadline = time.monotonic() + 240.0
        while time.monotonic() < deadline and not steady():
            assert sim.alive() and est.alive() and planner.alive(), \
                f'a node died; logs in {tmp_path}'
            peer.spin_for(0.2)
        t, s = setpoints()
        last_n = bekker_n[-1].vector if bekker_n else None
        state = (f'setpoint {s[-1] if s.size else None} kPa (spread {np.ptp(s) if s.size else None}), '  # noqa: E501
                 f'n {last_n.x if last_n else None} (identified {last_n.z if last_n else None}), '  # noqa: E501
                 f'true optimum {p_opt:.1f} kPa, interval {low:.1f}-{high:.1f} kPa; logs in '
                 f'{tmp_path}')
        assert steady(), f'not steady within 240 s: {state}'
        setpoint = float(np.mean(s))
        last = prediction[-1].position
        k_est, n_est = bekker_k[-1].vector, bekker_n[-1].vector
        _, z_true = window(truth_z, lambda m: m.vector.x, 1.0)
        z_pred = last[PRED['sinkage_predicted_current']]
        print(f'\nsteady at t = {t[-1]:.1f} s (sim): setpoint {setpoint:.2f} kPa against the '
              f'true optimum {p_opt:.2f} kPa ({setpoint / p_opt - 1:+.2%}; allowed '
              f'{low:.1f}-{high:.1f} kPa); estimate k {k_est.x:.4g} (true '
              f'{soil.modulus(model.tyre.width_m):.4g}, sigma {k_est.y:.2g}), n {n_est.x:.3f} '
              f'(true {soil.n}, sigma {n_est.y:.2g}); predicted sinkage at '
              f'{last[PRED["measured_pressure"]] / 1e3:.1f} kPa {z_pred * 1e3:.2f} mm, plant '
              f'{z_true.mean() * 1e3:.2f} mm; binding '
              f'{itf.PLANNER_CONSTRAINTS[int(last[PRED["binding"]])]}')
        assert k_est.z > 0.5 and n_est.z > 0.5           # k valid, n identified
        assert low <= setpoint <= high, state
        assert abs(z_pred / z_true.mean() - 1.0) <= SINKAGE_ACCURACY
