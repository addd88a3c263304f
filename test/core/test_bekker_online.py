"""The online Bekker fit (core/bekker_online.py) starts afresh on a soil it does not
explain, and only then: steady samples as the estimator gives them (the static sinkage of
``core.soil.identify`` plus the sensors' 0.7 mm noise, seeded)."""

import numpy as np
import pytest

from tyre_soil_ros.core.bekker_online import BekkerOnline, SteadyRule
from tyre_soil_ros.core.params import FEDA
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.soil import identify

LIBRARY = load_profiles()
NOMINAL = LIBRARY['paper_loose_sand']
F = 16_929.0
SIGMA_M = 7e-4                  # the fit's stated sample sigma (two 0.5 mm sensors)
NS = 1_000_000_000


def drive(online, soil, pressures, rng, t0_ns=0):
    """Offer one steady sample per period at each pressure (kPa) on ``soil``; returns the
    next stamp and the reasons samples were not taken."""
    period = int(online.rule.period_s * NS)
    t, skipped = t0_ns, []
    for p in pressures:
        z = identify(soil, FEDA, p, F).sinkage_m + rng.normal(0.0, SIGMA_M)
        why = online.offer(t, z, 0.0, p, F, F)
        if why:
            skipped.append(why)
        t += period
    return t, skipped


def soft_soils():
    return [n for n, s in LIBRARY.items()
            if 0.010 <= identify(s, FEDA, 276.0, F).sinkage_m <= FEDA.radius_m / 2]


def test_a_firmer_soil_restarts_the_fit_after_its_run():
    rng = np.random.default_rng(7)
    online = BekkerOnline(NOMINAL, FEDA)
    loose, dense = LIBRARY['paper_loose_sand'], LIBRARY['paper_dense_sand']
    # Sand, with the pressure moved 276 -> 200 kPa (n identified), then the firm road.
    t, _ = drive(online, loose, np.linspace(276.0, 200.0, 200), rng)
    assert online.estimate().n_identified
    t, skipped = drive(online, dense, [200.0] * 60, rng, t)
    run = online.rule.change_samples
    assert online.soil_changes == 1 and online.resets == 1
    # The run is held back, then becomes the new fit's first samples.
    assert skipped == ['unexplained'] * (run - 1)
    est = online.estimate()
    assert est.samples == 60 and not est.n_identified
    truth = identify(dense, FEDA, 200.0, F).sinkage_m
    # 60 samples of 0.7 mm noise on an 8 mm sinkage: the mean is within 3 sigma of the mean.
    assert online.fit.predict_sinkage_m(200.0, F) == pytest.approx(
        truth, abs=3 * SIGMA_M / np.sqrt(60))


@pytest.mark.parametrize('name', soft_soils())
def test_no_restart_on_one_soil_while_the_pressure_moves(name):
    """A CTIS ramp 276 -> 120 kPa and back on one soil, the nominal n wrong for most of the
    library: the fit keeps its samples (the law spread covers the nominal n's error)."""
    rng = np.random.default_rng(11)
    online = BekkerOnline(NOMINAL, FEDA)
    ramp = np.concatenate([np.full(40, 276.0), np.linspace(276.0, 120.0, 300),
                           np.linspace(120.0, 276.0, 300)])
    _, skipped = drive(online, LIBRARY[name], ramp, rng)
    assert online.soil_changes == 0, name
    # A stray sample beyond 4 sigma is allowed; it is dropped, not a restart.
    assert skipped.count('unexplained') <= 2


def test_change_rule_bounds():
    with pytest.raises(Exception, match='SteadyRule.change_sigmas = 0'):
        SteadyRule(change_sigmas=0.0)
    with pytest.raises(Exception, match='SteadyRule.change_samples = 0'):
        SteadyRule(change_samples=0)
