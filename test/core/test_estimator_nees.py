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


def test_unidentifiable_clay_keeps_an_honest_sinkage(library):
    """Wong's heavy clay WES 25: a sinkage of nanometres, K under no measurement's reach. Its
    NEES is of (sinkage, deflection), 2 dof. Without the variance floor on ln K the first-order
    EKF stopped ln K 12 below the truth with sigma 0.02 and put the sinkage 0.4 mm off at 3.6
    of its sigma: 31 % of the samples inside, 69 % above the bound (bench_estimator.py). With
    it, 90-96 % inside over six seeds; bounds: 2.5 % above is consistent, at most 10 % above
    and 85 % inside are asserted. K's sigma stays that of a bound (at least the floor's 0.25,
    so the node flags K invalid: valid_stiffness_rel_sigma 0.2)."""
    r = bench_estimator.run(library, ('heavy_clay_wes_25',), 4.0, seed=14)
    assert r['nees_dof'] == 2
    assert r['nees_above_95'] <= 0.10, r
    assert r['nees_inside_95'] >= 0.85, r
    assert r['counters'].get('stiffness_unidentified', 0) > 0


def test_the_floor_leaves_an_identifiable_soil_alone(library):
    """On dense sand (static sinkage 8 mm, the least of the identifiable library soils) the
    predicted sinkage F / K never falls below IDENTIFIABLE_SINKAGE_M: no floor, and K within
    1 % after convergence."""
    r = bench_estimator.run(library, ('paper_dense_sand',), 3.0, seed=15)
    assert r['counters'].get('stiffness_unidentified', 0) == 0
    assert abs(r['stiffness_error']) < 0.01


def test_mass_scale_does_not_drift_at_rest(library):
    """On the nominal soil itself the true mass scale is 1 (mu = 0). The masses leave no trace
    in a soil at rest; learned from the inputs' and the state's noise there, mu drifted to
    -1.4 +- 0.25 (5.6 sigma) in 6 s. Learned only while the soil moves, it stays within 3 of
    its sigmas of the truth."""
    r = bench_estimator.run(library, (NOMINAL,), 6.0, seed=16)
    assert abs(r['mass_scale']) <= 3.0 * r['mass_scale_sigma'], r


def test_motion_noise_is_a_density():
    """The unmodelled-dynamics noise of one step is a white acceleration of density
    (rel acc)^2 2 tau: over a second the velocity variance it adds is the same at 200 Hz and
    1 kHz (a per-step variance fixed in steps made a 1 kHz filter five times as confident of a
    model error it cannot see)."""
    from tyre_soil_ros.core.estimator import _motion_noise
    acc, rel, tau = (2.0, 1.0), 0.3, 0.0025          # Zs'', Zss'' (m/s^2)
    per_second = {hz: _motion_noise(acc, rel, 1.0 / hz, tau) * hz for hz in (200, 1000)}
    for i in (4, 5):
        assert per_second[200][i, i] == pytest.approx(per_second[1000][i, i], rel=1e-12)
        assert per_second[200][i, i] == pytest.approx((rel * acc[i - 4]) ** 2 * 2 * tau)
