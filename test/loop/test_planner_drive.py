"""The demo's optimal run without DDS: the drive of ``make demo`` through the simulator's,
the estimator's and the planner's loops, in simulated time.

``make demo`` runs the drive of ``tools/demo_analysis.py`` (road ``paper_dense_sand`` at
60 km/h, loose sand at 10 km/h, the road again at 30 km/h) three times over DDS; its
``optimal`` run is the simulator (pressure plant and actuation), the estimator (shipped
parameters: it is not told the soil) and the planner (shipped parameters). Here the same
three loops are composed by hand (:func:`drive`): :class:`SimulatorLoop` with the demo's
simulator parameters, each sample handed to :class:`EstimatorFrontEnd` and
:class:`PlannerLoop` as their nodes do, the estimator's Bekker estimate to the planner after
each steady sample, and the planner's setpoint into the simulator's pressure channel every
decision period. What DDS adds (transport delay, a loaded machine) is left out; the noise
is the demo's seed.

**The tolerance** on the second road: the estimator states (doc/estimator.md) the predicted
steady sinkage after one pressure change within 10 % of the plant's at 100-700 kPa; the
optimum of every Bekker law that accurate lies in ``core.mobility.optimum_interval`` (as in
test/system/test_planner_estimator.py), here at the planner's decision speed on the road,
30 + 5 km/h: 144.4-172.1 kPa around the true soil's 150.6 kPa (the lower end is p_min).

**What this measured** (``python test/loop/test_planner_drive.py`` prints the trace): with
the fit as it was, the planner ended the second road at 190.4 kPa (the demo over DDS:
185-191). Two causes, separated on the recorded samples: (1) the fit's n on the road was
never identified: its own n was 0.94 +- 0.13 (13.5 %, above the 10 % that flags it), so the
planner got the nominal profile's n = 1.1 with the k fitted to it, whose optimum is 190.4
kPa; (2) the first samples after the terrain change were turning points of the wheel's
ringing on the new soil and biased that n from 0.80 to 0.94 (without them: 0.80 +- 0.095,
optimum 152.0 kPa; with them but used: 170.1 kPa). Now (``core/soil_fit.py``: n is the
posterior with the library's prior beyond the pressure span; ``core/bekker_online.py``: a
restarted fit settles 1 s): 151.4-155.5 kPa over the last 5 s at seed 1 (n 0.794 +- 0.147),
145.0 kPa at the end at seed 2 (n 0.744 +- 0.130).
"""

import math

import numpy as np
import pytest

from tyre_soil_ros.core.mobility import optimise, optimum_interval
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.loop.estimator import EstimatorFrontEnd
from tyre_soil_ros.loop.planner import Output, PlannerLoop
from tyre_soil_ros.loop.simulator import SimulatorLoop
from tyre_soil_ros.schemas import estimator as estimator_schema
from tyre_soil_ros.schemas import planner as planner_schema
from tyre_soil_ros.schemas import simulator as simulator_schema
from tyre_soil_ros.tools import demo_analysis as da

NS = 1_000_000_000
#: Steps of the plant per hand-over to the estimator and the planner (5 ms: the sensors'
#: period at their default 200 Hz).
CHUNK = 5
#: The estimator's stated accuracy of the predicted steady sinkage (doc/estimator.md).
SINKAGE_ACCURACY = 0.10
SEED = da.RUNS['optimal'][2]


def defaults(schema):
    return {p.name: p.default for p in schema}


def drive(seed=SEED, duration_s=da.DURATION_S, trace=None):
    """The demo's optimal run offline; returns (decisions, Bekker estimates, estimator front
    end). decisions: (t s, setpoint kPa, target kPa, binding, plant pressure kPa, k, n) per
    decision; Bekker estimates: (stamp s, BekkerEstimate) as the estimator publishes them.
    ``trace``: callable given a line per simulated second."""
    library = load_library()
    values = defaults(simulator_schema.SCHEMA)
    # bringup.loop_commands' simulator parameters for the demo's runs (demo.commands).
    values.update(soil_profile=da.ROAD_SOIL, plant='pressure', load_scenario='step',
                  publish_clock=True)
    values.update(da.simulator_parameters(da.RUNS['optimal'][0], seed))
    sim = SimulatorLoop(values)
    now = [0]
    est = EstimatorFrontEnd(defaults(estimator_schema.SCHEMA), library, lambda: now[0])
    planner = PlannerLoop(defaults(planner_schema.SCHEMA))
    period = int(planner.values['decision_period_s'] * NS)
    next_decision, next_trace = period, 0.0
    decisions, bekker = [], []
    for _ in range(int(round(duration_s / sim.dt)) // CHUNK):
        samples = sim.advance(CHUNK)
        now[0] = t = sim.sim_time_ns
        for s in samples:
            if s.stream in ('wheel', 'deflection'):
                out = est.on_position(s.stream, s.stamp_ns, list(s.value))
                if out is not None and out.valid:
                    planner.sinkage(out.estimate.sinkage_m)
                b = est.take_bekker()
                if b is not None:
                    planner.bekker_k(b.k, b.k_sigma, b.k_valid, t)
                    planner.bekker_n(b.n, b.n_sigma, b.n_identified, t)
                    bekker.append((b.stamp_ns / NS, b))
            elif s.stream == 'load':
                est.on_load(s.stamp_ns, s.value)
                planner.load(s.value, t)
            elif s.stream == 'actuator_force':
                est.on_force('actuator_force', s.stamp_ns, s.value)
            elif s.stream == 'pressure':
                est.on_pressure(s.stamp_ns, s.value[0])
                planner.pressure(s.value[0] / 1e3, t)
            elif s.stream == 'speed':
                planner.speed(s.value, t)
        if t < next_decision:
            continue
        next_decision += period
        for action in planner.decide(t):
            if isinstance(action, Output):
                sim.channels['pressure'].offer(action.setpoint_kpa * 1e3, action.stamp_ns, t)
        k, n = planner.bekker['k'], planner.bekker['n']
        decisions.append((t / NS, planner.limiter.value if planner.limiter else math.nan,
                          planner.target_kpa, planner.binding, sim.plant.pressure_kpa,
                          k[0] if k else math.nan, n[0] if n else math.nan))
        if trace and t / NS >= next_trace:
            next_trace += 1.0
            fit = est.bekker.estimate()
            trace(f't {t / NS:5.1f} s  setpoint {decisions[-1][1]:6.1f}  target '
                  f'{planner.target_kpa:6.1f}  tyre {sim.plant.pressure_kpa:6.1f} kPa  '
                  f'{planner.binding:18s}  planner k {decisions[-1][5]:.4g} '
                  f'n {decisions[-1][6]:.3f}  fit: {fit.samples if fit else 0} samples, '
                  f'span {fit.pressure_span_kpa if fit else 0:.1f} kPa, n '
                  f'{fit.n if fit else math.nan:.3f} +- {fit.n_sigma if fit else math.nan:.3f}'
                  f'{" identified" if fit and fit.n_identified else ""}')
    return decisions, bekker, est


@pytest.fixture(scope='module')
def run():
    return drive()


def planner_model():
    return planner_schema.build_model(defaults(planner_schema.SCHEMA))


def road_tolerance():
    """(true optimum, lowest, highest) on the second road at the decision speed (kPa)."""
    soil, model = load_library()[da.ROAD_SOIL], planner_model()
    margin = next(p.default for p in planner_schema.SCHEMA if p.name == 'speed_margin_kmh')
    speed = da.speed_mps(da.DURATION_S) * 3.6 + margin
    p_true = optimise(soil, da.LOAD_N, speed, None, model).optimal_pressure_kpa
    low, high = optimum_interval(soil, da.LOAD_N, speed, model, SINKAGE_ACCURACY)
    return p_true, low, high


def tail(decisions, key):
    """The decisions of the last TAIL_S of a segment of demo_analysis.SEGMENTS."""
    _, _, end = da.SEGMENTS[key]
    return [d for d in decisions if end - da.TAIL_S <= d[0] < end]


def test_the_second_road_ends_at_the_true_soils_optimum_within_the_stated_accuracy(run):
    decisions, _, _ = run
    p_true, low, high = road_tolerance()
    assert p_true == pytest.approx(150.6, abs=0.1)
    assert (low, high) == pytest.approx((144.4, 172.1), abs=0.5)
    setpoints = [d[1] for d in tail(decisions, 'road_slow')]
    steady = float(np.mean(setpoints))
    print(f'second road: planner setpoint {steady:.1f} kPa over the last {da.TAIL_S:g} s '
          f'(range {min(setpoints):.1f}-{max(setpoints):.1f}); true optimum {p_true:.1f}, '
          f'tolerance {low:.1f}-{high:.1f} kPa')
    assert low <= min(setpoints) and max(setpoints) <= high, (steady, low, high)
    assert all(d[3] == 'none' for d in tail(decisions, 'road_slow'))   # interior, no limit


def test_the_road_fit_skips_the_ringing_and_its_n_is_honest(run):
    """The estimator's fit on the second road: no sample before the settling after the
    terrain change has passed, and the n the planner receives is within 3 of its stated
    sigmas of the road's (the nominal n = 1.1 with sigma 0 was not)."""
    decisions, bekker, est = run
    change = da.TERRAIN[1][0]
    road = [(t, b) for t, b in bekker if t >= change]
    assert road[0][0] >= change + est.bekker.rule.settle_s
    assert not road[0][1].k_valid                      # a new fit: the planner holds
    last = road[-1][1]
    n_true = load_library()[da.ROAD_SOIL].n
    print(f'second road: fit n {last.n:.3f} +- {last.n_sigma:.3f} (true {n_true}), '
          f'{last.samples} samples over {last.pressure_span_kpa:.1f} kPa')
    assert last.k_valid and last.pressure_span_kpa >= 30.0
    assert abs(last.n - n_true) <= 3.0 * last.n_sigma
    assert decisions[-1][6] == last.n


def test_the_first_road_and_the_sand_end_at_their_limits(run):
    """The demo's other two segments, as its table states them: the speed table at 276 kPa
    on the first road (60 km/h), the deflection limit on the loose sand (10 km/h)."""
    decisions, _, _ = run
    fast, sand = tail(decisions, 'road_fast'), tail(decisions, 'sand_slow')
    # Both limits follow the measured load (50 N of noise): p_min by (F / F_ref)^(1/0.657),
    # 1.2 kPa per sigma; the deflection limit's Kt(p) = F / delta_max, 0.6 kPa per sigma.
    assert {d[3] for d in fast} == {'speed_min_pressure'}
    assert all(d[1] == pytest.approx(276.0, abs=5.0) for d in fast)
    assert {d[3] for d in sand} == {'max_deflection'}
    limit = planner_model().deflection_limit_kpa(da.LOAD_N)
    assert all(d[1] == pytest.approx(limit, abs=3.0) for d in sand)


if __name__ == '__main__':
    import sys
    drive(int(sys.argv[1]) if len(sys.argv) > 1 else SEED, trace=print)
    print('true optimum and tolerance on the second road (kPa): %.1f, %.1f-%.1f'
          % road_tolerance())
