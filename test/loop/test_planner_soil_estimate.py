"""The planner's soil input on every soft soil of the library: the estimator's Bekker estimate
after one pressure change of 50 kPa predicts the plant's steady sinkage over the whole CTIS
range within 10 % (issue 17's target), through the estimator's own samples.

The estimator front end (shipped parameters; its nominal profile is loose sand, n = 1.1, so
on most soils its prior n is wrong) is fed the pressure plant's sensors as the simulator
gives them (wheel and deflection at 200 Hz with 0.5 mm and 0.01 m/s of noise, the load at
200 Hz with 50 N, the tyre pressure at 20 Hz with 1 kPa), the plant at its static state
under the nominal load at 276 kPa, the CTIS commanded to 226 kPa at 3 s (10 kPa/s behind
its 5 s lag). After 25 s the fit's prediction is compared with the plant's own static
sinkage at 61 pressures of 100-700 kPa (the plant built at each), and so is the planner's:
``core.mobility``'s chain with the estimated k and n on the planner's tyre model (the
carcass + air-spring stiffness, which differs from the plant's table by up to 2.1 % below
276 kPa, ``core/tyre_model.py``). ``test/core/test_soil_fit.py`` checks the fit alone on
the plant's state with sensor-like noise.

Measured (``pytest -s`` prints it): the worst error of the fit's prediction is 0.0-1.5 % on
the nine soils, the planner's 0.7-1.7 %, where the fitted n is up to 2 % high. With the
tyre pressure at the simulator's 100 Hz instead of 20 Hz the fit's worst is 1.0-2.5 %, the
planner's 1.1-2.8 %, at 700 kPa, n 2-4 % high. That bias is the samples' pressure: the
estimator pairs each sinkage with its low-passed tyre pressure (0.5 s), which lags a
10 kPa/s ramp by about 5 kPa; paired with the plant's pressure instead, the fit's worst
error is 0.1-0.9 % (dry_sand_lll, rubicon_sandy_loam_43, clayey_soil_thailand_38).
"""

from dataclasses import replace
import functools

import numpy as np
import pytest

from tyre_soil_ros.core.mobility import bekker_soil
from tyre_soil_ros.core.params import FEDA
from tyre_soil_ros.core.plant import Plant
from tyre_soil_ros.core.profiles import load_library
from tyre_soil_ros.core.soil import identify
from tyre_soil_ros.loop.estimator import EstimatorFrontEnd
from tyre_soil_ros.schemas import estimator as estimator_schema
from tyre_soil_ros.schemas import planner as planner_schema
from test_estimator_loop import Clock, pressure_run

F = 16_929.0
LIBRARY = load_library()
TARGET = 0.10


def soft_soils():
    """The library's soft soils (as test/core/test_soil_fit.py: sinkage at 276 kPa between
    10 mm and half the radius; paper_loose_sand is dry_sand_lll's copy)."""
    return [name for name, s in LIBRARY.items() if name != 'paper_loose_sand'
            and 0.010 <= identify(s, FEDA, 276.0, F).sinkage_m <= FEDA.radius_m / 2]


@functools.lru_cache(maxsize=None)
def run(name, seconds=25.0):
    """(pressures kPa, plant truth m, fit's prediction m, planner's prediction m, estimate)
    of one soil (module docstring; the stimulus is test_estimator_loop.pressure_run's)."""
    clock = Clock()
    front = EstimatorFrontEnd({p.name: p.default for p in estimator_schema.SCHEMA}, LIBRARY,
                              clock)
    plant = pressure_run(front, clock, LIBRARY[name], seconds)
    ctis = plant.config.ctis
    ps = np.linspace(ctis.pressure_min_kpa, ctis.pressure_max_kpa, 61)
    truth = np.array([Plant(replace(plant.config, pressure_kpa=p)).static_state(F)[1]
                      for p in ps])
    estimate = front.bekker.estimate()
    model = planner_schema.build_model({p.name: p.default for p in planner_schema.SCHEMA})
    planner = model.curve(bekker_soil(estimate.k, estimate.n, LIBRARY[name]), F,
                          ps)['sinkage_m']
    return ps, truth, front.bekker.fit.predict_sinkage_m(ps, F), planner, estimate


def worst(ps, truth, predicted):
    """(largest relative error, the pressure where it is)."""
    error = predicted / truth - 1.0
    i = int(np.argmax(np.abs(error)))
    return float(error[i]), float(ps[i])


def test_the_soft_soils_are_the_librarys():
    assert len(soft_soils()) == 9 and 'dry_sand_lll' in soft_soils()


@pytest.mark.parametrize('name', soft_soils())
def test_one_50_kpa_change_predicts_the_steady_sinkage_over_the_ctis_range(name):
    ps, truth, fit, planner, estimate = run(name)
    assert ps[0] == 100.0 and ps[-1] == 700.0
    assert estimate.k_valid and estimate.pressure_span_kpa >= 49.0, estimate
    fit_error, fit_at = worst(ps, truth, fit)
    planner_error, planner_at = worst(ps, truth, planner)
    print(f'{name}: fit {fit_error * 100:+.2f} % at {fit_at:.0f} kPa, planner '
          f'{planner_error * 100:+.2f} % at {planner_at:.0f} kPa; n {estimate.n:.3f} +- '
          f'{estimate.n_sigma:.3f} (true {LIBRARY[name].n})')
    assert abs(fit_error) <= TARGET and abs(planner_error) <= TARGET


if __name__ == '__main__':
    for soil in soft_soils():
        test_one_50_kpa_change_predicts_the_steady_sinkage_over_the_ctis_range(soil)
