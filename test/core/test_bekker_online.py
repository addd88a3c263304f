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
    # The run is held back, then dropped with the restart (taken in the change's
    # transient); the new fit settles for settle_s (not due: 19 periods of 0.05 s).
    settle = round(online.rule.settle_s / online.rule.period_s) - 1
    assert skipped == ['unexplained'] * (run - 1) + ['restarted'] + ['not_due'] * settle
    est = online.estimate()
    taken = 60 - run - settle
    assert est.samples == taken and not est.n_identified
    truth = identify(dense, FEDA, 200.0, F).sinkage_m
    # 36 samples of 0.7 mm noise on an 8 mm sinkage: the mean is within 3 sigma of the mean.
    assert online.fit.predict_sinkage_m(200.0, F) == pytest.approx(
        truth, abs=3 * SIGMA_M / np.sqrt(taken))


#: The ringing of the sinkage after the demo drive's terrain change onto paper_dense_sand
#: (measured offline, test/loop/test_planner_drive.py): about 8.7 Hz, 4 mm at first, decaying
#: with a time constant of about 0.27 s (4.0, 1.7, 1.1 and 0.7 mm at its peaks 0, 0.23, 0.35
#: and 0.47 s after the first), about a steady 5.9 mm.
RING_HZ, RING_M, RING_TAU_S, RING_MEAN_M = 8.7, 4e-3, 0.27, 5.9e-3


def ringing(t_s):
    """(sinkage m, rate m/s) of the ringing at t (s after the change)."""
    w = 2 * np.pi * RING_HZ
    decay = RING_M * np.exp(-t_s / RING_TAU_S)
    return (RING_MEAN_M + decay * np.cos(w * t_s),
            decay * (-w * np.sin(w * t_s) - np.cos(w * t_s) / RING_TAU_S))


@pytest.mark.parametrize('settle_s', [0.0, SteadyRule().settle_s])
def test_a_restarted_fit_settles_before_it_samples_the_ringing(settle_s):
    """After a restart the estimator offers every 5 ms stamp while none is taken; the rate
    rule alone takes the turning points of the ringing (its farthest sinkage: on average
    more than 5 % off the steady one in the first second, the first one more than 20 %),
    the default settling only its tail (within 2 %: 4 mm decayed for 1 s)."""
    online = BekkerOnline(NOMINAL, FEDA, SteadyRule(settle_s=settle_s))
    online.reset()
    taken = []
    for i in range(400):                                # 2 s at 200 Hz
        t_s = i * 0.005
        t_ns = int(round(t_s * NS))
        if not online.due(t_ns):
            continue
        z, rate = ringing(t_s)
        if online.offer(t_ns, z, rate, 200.0, F, F) is None:
            taken.append((t_s, z))
    first = [abs(z / RING_MEAN_M - 1.0) for t_s, z in taken if t_s < 1.0 + settle_s]
    if settle_s == 0.0:
        assert np.mean(first) > 0.05 and max(first) > 0.2
    else:
        assert min(t for t, _ in taken) >= settle_s and max(first) < 0.02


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
