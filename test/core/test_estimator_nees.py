"""The estimator's uncertainties are honest: NEES against chi-square bounds on seeded runs.

The scenarios are bench/bench_estimator.py's (its ``run``: the paper or pressure plant under
the simulator's load step, sensors sampled and seeded as the simulator does, the filter in
its default configuration with the nominal profile paper_loose_sand). NEES of (sinkage,
deflection, ln K), 3 dof, of one run from the load step on. A consistent filter has 2.5 % of
its samples above the 97.5 % chi-square quantile and a time average of 3 inside the interval
for the run's effective number of independent samples (core.estimator_health). Over-confidence
is what a planner cannot survive; a filter more cautious than needed costs it only margin, so
the lower side is bounded loosely (the filter's time-averaged NEES is about half its dof on a
wheel at rest: doc/estimator.md "Honest uncertainties").
"""

import math
import os
import sys

import numpy as np
import pytest

from tyre_soil_ros.core.estimator import EstimatorConfig, SoilStiffnessEKF
from tyre_soil_ros.core.estimator_config import library_spread
from tyre_soil_ros.core.estimator_health import integrated_autocorrelation_time
from tyre_soil_ros.core.profiles import load_profiles

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', 'bench'))
import bench_estimator  # noqa: E402

NOMINAL = bench_estimator.NOMINAL_PROFILE


@pytest.fixture(scope='module')
def library():
    return load_profiles()


def test_defaults_are_the_library_spread(library):
    """The prior and the unmodelled-dynamics and pressure-law spreads are the shipped
    library's around the nominal profile (to the two figures the defaults carry)."""
    spread = library_spread(library, library[NOMINAL])
    cfg = EstimatorConfig(soil=library[NOMINAL])
    assert spread['soils'] >= 10
    assert cfg.initial_log_stiffness_sigma == pytest.approx(spread['log_stiffness'], abs=0.02)
    assert cfg.dynamics_rel_sigma == pytest.approx(spread['dynamics'], abs=0.005)
    assert cfg.pressure_stiffness_spread == pytest.approx(spread['pressure_law'], abs=0.005)


SCENARIOS = {
    # far from the prior: K 12.6 times the nominal, masses 1.2 times
    'dense sand': dict(soils=('paper_dense_sand',), duration_s=4.0, seed=11),
    # K 11.9 times the nominal, n 0.4 against 1.1
    'sandy loam Michigan 23': dict(soils=('sandy_loam_michigan_23',), duration_s=4.0,
                                   seed=12),
    # the pressure moving: CTIS 276 -> 226 kPa at 10 kPa/s on the pressure plant
    'deflation': dict(soils=(NOMINAL,), duration_s=9.0, seed=13, kind='pressure',
                      setpoint_kpa=lambda t: 276.0 if t < 2.0 else 226.0),
}


@pytest.mark.parametrize('name', sorted(SCENARIOS))
def test_nees_is_not_over_confident(library, name):
    r = bench_estimator.run(library, **SCENARIOS[name])
    assert r['nees_dof'] == 3
    lo, hi = r['nees_time_average_bounds_95']
    # Over-confidence: at most 5 % of the samples above the 97.5 % quantile (2.5 % expected)
    # and the time average not above its upper bound.
    assert r['nees_above_95'] <= 0.05, r
    assert r['nees_time_average'] <= hi, r
    # Not grossly cautious: the time average above a third of its dof.
    assert r['nees_time_average'] >= 1.0, r
    assert r['nees_inside_95'] >= 0.85, r


def test_the_pressure_low_pass_lag_is_inverted(library):
    """Fed a ramp through the node's first-order low-pass (0.5 s), the filter takes Kt at the
    ramp's pressure, not at the lagging one (5 kPa behind at 10 kPa/s)."""
    est = SoilStiffnessEKF(EstimatorConfig(soil=library[NOMINAL]))
    tyre = est.config.tyre
    dt, tau, y, applied = 0.01, est.config.pressure_input_lag_s, 276.0, None
    worst = 0.0
    for k in range(1, 801):
        t = k * dt
        p = max(276.0 - 10.0 * max(t - 1.0, 0.0), 200.0)
        y += (1.0 - math.exp(-dt / tau)) * (p - y)
        est.predict(dt, 16_929.0)
        if applied is None or abs(y - applied) > 0.5:
            est.set_tyre_pressure(y)
            applied = y
        if t > 2.0:
            kt_error = est.model.nominal_elements.kt / tyre.stiffness(p) - 1.0
            worst = max(worst, abs(kt_error))
    # Uncompensated the lag is 5 kPa: Kt 1.5 % high. Inverted: within the 0.5 kPa step of
    # the updates and the rate's error, 0.4 %.
    lagging = tyre.stiffness(205.0) / tyre.stiffness(200.0) - 1.0
    assert lagging > 0.01
    assert worst < 0.004


def test_stiffness_is_not_learned_unloaded(library):
    """With no load on the wheel the sinkage F/K is nil whatever K is: the updates leave
    ln K at its prior (its variance only grows by the random walk)."""
    est = SoilStiffnessEKF(EstimatorConfig(soil=library[NOMINAL]))
    rng = np.random.default_rng(3)
    est.reset([0.0, 0.0], [0.0, 0.0], 0.0)
    x0, p0 = est.x[6], est.P[6, 6]
    for _ in range(200):
        est.predict(0.005, rng.normal(0.0, 50.0))
        est.update('wheel', [rng.normal(0.0, 5e-4), rng.normal(0.0, 0.01)])
        est.update('deflection', [rng.normal(0.0, 5e-4), rng.normal(0.0, 0.01)])
    walk = est.config.noise.stiffness_walk ** 2 * 1.0
    assert est.x[6] == pytest.approx(x0, abs=1e-9)
    assert est.P[6, 6] == pytest.approx(p0 + walk, rel=1e-6)


def test_integrated_autocorrelation_time_of_an_ar1_series():
    """An AR(1) series x_k = a x_k-1 + e has tau = (1 + a) / (1 - a) (9 for a = 0.8); white
    noise 1."""
    rng = np.random.default_rng(5)
    e = rng.normal(size=200_000)
    x = np.empty_like(e)
    x[0] = e[0]
    for k in range(1, e.size):
        x[k] = 0.8 * x[k - 1] + e[k]
    assert integrated_autocorrelation_time(x) == pytest.approx(9.0, rel=0.1)
    assert integrated_autocorrelation_time(e) == pytest.approx(1.0, abs=0.1)
