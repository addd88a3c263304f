"""Mobility-optimal pressure (core/mobility.py, core/tyre_model.py): closed forms by hand, the
optimum against a brute-force grid on the documented formulas, each limit binding, the speed
advisory against p_min(v), bad input."""

import math

import numpy as np
import pytest

from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.mobility import (FEDA_PRESETS, FEDA_SECTION_HEIGHT_M, FlexingLoss,
                                         Limits, LoadRating, MobilityModel, optimise,
                                         optimum_interval, paper_law_pressure_kpa, Preset,
                                         soilflex_peak_stress_kpa, SpeedTable, Traction)
from tyre_soil_ros.core.params import FEDA, HMMWV
from tyre_soil_ros.core.plant import Ctis
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.soil import identify
from tyre_soil_ros.core.tyre_model import (FEDA_AIR_SPRING, FEDA_AIR_SPRING_TYRE,
                                           fit_air_spring, invert_table_stiffness,
                                           table_stiffness)

F = 16_929.0
LIBRARY = load_profiles()
MODEL = MobilityModel()


def passable(model=MODEL):
    """Library soils whose sinkage at 276 kPa and the nominal load is below the radius."""
    return [s for name, s in LIBRARY.items() if not name.startswith('paper_')
            and identify(s, model.tyre, 276.0, F).sinkage_m < model.tyre.radius_m]


# -- tyre stiffness model ------------------------------------------------------------------
def test_air_spring_fit_reproduces_the_feda_table():
    fit = FEDA_AIR_SPRING
    # Least squares on the 4 points of the table (by hand: slope 1166.4 N/m/kPa, 83.14 kN/m).
    assert fit.inflation_n_per_m_per_kpa == pytest.approx(1166.43, abs=0.01)
    assert fit.carcass_n_per_m == pytest.approx(83_138.0, abs=1.0)
    kt = fit.stiffness(FEDA.pressure_table_kpa)
    assert np.max(np.abs(kt / np.array(FEDA.kt_table_n_per_m) - 1.0)) <= 0.004
    assert fit.max_fit_residual == pytest.approx(0.00356, abs=1e-5)
    assert list(fit.in_data([100.0, 276.0, 500.0, 655.0, 700.0])) == [
        False, True, True, True, False]


def test_air_spring_tyre_is_exact_at_every_pressure():
    tyre = FEDA_AIR_SPRING_TYRE
    for p in (100.0, 150.0, 276.0, 400.0, 655.0, 700.0):
        assert tyre.stiffness(p) == pytest.approx(83_137.97 + 1166.4268 * p, rel=1e-6)
    assert tyre.pressure_min_kpa == 100.0
    assert tyre.damping(276.0) == FEDA.damping(276.0)


def test_air_spring_fit_rejects_a_falling_table():
    from dataclasses import replace
    bad = replace(FEDA, kt_table_n_per_m=(9e5, 8e5, 7e5, 6e5), pressure_min_kpa=276.0,
                  pressure_max_kpa=655.0)
    with pytest.raises(ParameterError, match='fit_air_spring'):
        fit_air_spring(bad)


@pytest.mark.parametrize('tyre', [FEDA, HMMWV, FEDA_AIR_SPRING_TYRE])
def test_vectorised_stiffness_equals_the_tyre(tyre):
    ps = np.linspace(tyre.pressure_min_kpa, tyre.pressure_max_kpa, 37)
    assert np.allclose(table_stiffness(tyre, ps), [tyre.stiffness(p) for p in ps],
                       rtol=1e-12)
    for p in ps:
        assert invert_table_stiffness(tyre, tyre.stiffness(p)) == pytest.approx(p, abs=1e-9)


# -- closed forms, hand-derived -------------------------------------------------------------
def test_compaction_resistance_of_the_datasheet_reference_case():
    # The reference case of doc/model.md §6: FEDA at 276 kPa, 16 929 N, dry sand LLL:
    # z0 = 103.74 mm,
    # k = 0.99e3/0.335 + 1528.43e3 = 1 531 385 N/m^3.1; Rc = b k z^2.1 / 2.1
    # = 0.335 * 1531385 * 0.10374^2.1 / 2.1 = 2095.9 N.
    model = MobilityModel(tyre=FEDA)
    c = model.curve(LIBRARY['dry_sand_lll'], F, [276.0])
    assert c['sinkage_m'][0] == pytest.approx(0.10374, abs=1e-5)
    assert c['deflection_m'][0] == pytest.approx(0.0416, abs=1e-4)
    assert c['compaction_resistance_N'][0] == pytest.approx(2095.9, rel=1e-3)
    # Schuring: f0 F (p/p0)^-0.4 = 0.01 * 16929 = 169.29 N at p0.
    assert c['flexing_resistance_N'][0] == pytest.approx(169.29, abs=0.01)
    # Janosi-Hanamoto, s = 0.2, K = 0.025 m, l = 0.3990 m, A = 0.13367 m^2, c = 1.04 kPa,
    # phi = 28 deg: (A c + F tan phi) (1 - K/(s l)(1 - exp(-s l/K))) = 6394.5 N.
    assert c['gross_traction_N'][0] == pytest.approx(6394.5, abs=0.5)
    assert c['drawbar_pull_N'][0] == pytest.approx(6394.5 - 2095.9 - 169.29, abs=2.0)


def test_flexing_loss_by_hand():
    loss = FlexingLoss()
    # Half the reference pressure: 0.01 * 16929 * 2^0.4 = 223.38 N.
    assert loss.force_n(138.0, F) == pytest.approx(223.38, abs=0.01)
    assert FlexingLoss(load_exponent=0.5).force_n(276.0, 4 * F) == pytest.approx(
        0.01 * 4 * F * 2.0, rel=1e-12)


def test_soilflex_peak_stress_by_hand():
    # At the recommended pressure the log term vanishes: 34.4 + 1.13*276 + 0.72*16.929.
    assert float(soilflex_peak_stress_kpa(276.0, F, 276.0)) == pytest.approx(358.469,
                                                                             abs=1e-3)
    # 100 kPa: 34.4 + 113 + 12.189 - 33.4 ln(100/276) = 193.50 kPa.
    assert float(soilflex_peak_stress_kpa(100.0, F, 276.0)) == pytest.approx(193.50, abs=0.01)


def test_speed_table_by_hand():
    table = SpeedTable()
    # TM 9-2320-364-10 front ratios to highway, highway = 276 kPa at 16 929 N.
    assert [p.pressure_kpa for p in FEDA_PRESETS] == pytest.approx(
        [276 * 15 / 65, 276 * 20 / 65, 276 * 34 / 65, 276.0])
    assert table.min_pressure_kpa(30.0, F) == pytest.approx(144.369, abs=1e-3)
    assert table.min_pressure_kpa(0.0, F) == pytest.approx(63.692, abs=1e-3)
    assert table.min_pressure_kpa(48.0, F) == pytest.approx(144.369, abs=1e-3)
    assert table.min_pressure_kpa(48.01, F) == pytest.approx(276.0)
    # Twice the load: (2)^(1/0.65667) = 2.8736 times the pressure.
    assert table.min_pressure_kpa(100.0, 2 * F) == pytest.approx(276.0 * 2.87355, rel=1e-5)
    assert LoadRating().pressure_kpa(F) == pytest.approx(276.0)


def test_deflection_limit_by_hand():
    # r h = 0.35 * 0.65 * 0.335 = 76.21 mm; Kt >= 16929 / 0.0762125 = 222 129 N/m;
    # p = (222129 - 83138) / 1166.43 = 119.16 kPa on the air-spring FEDA.
    assert FEDA_SECTION_HEIGHT_M == pytest.approx(0.21775)
    assert MODEL.deflection_limit_kpa(F) == pytest.approx(119.16, abs=0.01)


# -- the optimum against a brute-force grid -------------------------------------------------
def _reference_bounds(load_n, speed_kmh, model):
    """The admissible interval from the documented limits, computed independently."""
    presets = sorted(model.limits.speed_table.presets, key=lambda p: p.max_speed_kmh)
    scale = (load_n / 16_929.0) ** (1.0 / model.limits.speed_table.rating.exponent)
    p_speed = next(p.pressure_kpa for p in presets if p.max_speed_kmh >= speed_kmh) * scale
    kt_needed = load_n / (model.limits.max_deflection_ratio * FEDA_SECTION_HEIGHT_M)
    lo, hi = 1.0, 2000.0                      # bisection on Kt = Kc + a p
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if FEDA_AIR_SPRING.stiffness(mid) < kt_needed else (lo, mid)
    return max(100.0, p_speed, 0.5 * (lo + hi)), 700.0


def _reference_resistance(soil, load_n, p, model):
    """R = b k z^(n+1)/(n+1) + f0 F (p/p0)^-0.4 with z from core.soil.identify."""
    ident = identify(soil, model.tyre, p, load_n)
    b, n = model.tyre.width_m, soil.n
    rc = b * ident.bekker_modulus * ident.sinkage_m ** (n + 1) / (n + 1)
    return rc + 0.010 * load_n * (p / 276.0) ** -0.4


def test_optimum_equals_brute_force_grid_search():
    """Random soils, loads and speeds (seeded); 2001-point grid over the admissible range.

    Tolerance: the optimiser must be at least as good as the grid (its refinement contains
    the grid's best cell and both ends), and no more than 1e-6 R better: the grid step is
    <= 0.3 kPa, so near an interior minimum the grid misses by R'' h^2 / 8, about 1e-7 R
    here, and at a limit the grid contains the limit itself.
    """
    rng = np.random.default_rng(17)
    soils = passable()
    for _ in range(12):
        soil = soils[rng.integers(len(soils))]
        load = float(rng.uniform(9e3, 24e3))
        speed = float(rng.uniform(0.0, 100.0))
        decision = optimise(soil, load, speed, 276.0, MODEL)
        lo, hi = _reference_bounds(load, speed, MODEL)
        assert decision.lower_bound_kpa == pytest.approx(lo, abs=1e-6)
        assert decision.upper_bound_kpa == pytest.approx(hi, abs=1e-9)
        grid = np.linspace(lo, hi, 2001)
        r = np.array([_reference_resistance(soil, load, p, MODEL) for p in grid])
        best = float(r.min())
        r_opt = _reference_resistance(soil, load, decision.optimal_pressure_kpa, MODEL)
        assert decision.resistance_optimal_n == pytest.approx(r_opt, rel=1e-9)
        assert r_opt <= best * (1.0 + 1e-9), (soil.name, load, speed)
        assert r_opt >= best * (1.0 - 1e-6), (soil.name, load, speed)
        if not decision.interior:
            assert decision.optimal_pressure_kpa == pytest.approx(
                grid[int(np.argmin(r))], abs=1e-6)


def test_vectorised_curve_equals_identify():
    rng = np.random.default_rng(3)
    for soil in passable():
        p = float(rng.uniform(100.0, 700.0))
        load = float(rng.uniform(8e3, 25e3))
        c = MODEL.curve(soil, load, [p])
        ident = identify(soil, MODEL.tyre, p, load)
        assert c['sinkage_m'][0] == pytest.approx(ident.sinkage_m, rel=1e-12)
        assert c['contact_area_m2'][0] == pytest.approx(ident.contact_area_m2, rel=1e-12)
        assert c['deflection_m'][0] == pytest.approx(ident.deflection_m, rel=1e-12)


# -- each limit binds in a case built for it ------------------------------------------------
def test_speed_minimum_pressure_binds_on_soft_sand_at_cross_country_speed():
    d = optimise(LIBRARY['dry_sand_lll'], F, 30.0, 276.0)
    assert d.binding_constraint == 'speed_min_pressure' and not d.interior
    assert d.optimal_pressure_kpa == pytest.approx(144.369, abs=1e-3)
    assert d.stiffness_extrapolated                      # below the 276 kPa data
    assert d.saving_n > 0.0 and d.saving_fraction == pytest.approx(
        d.saving_n / d.resistance_current_n)


def test_deflection_limit_binds_at_mud_speed():
    d = optimise(LIBRARY['dry_sand_lll'], F, 10.0, 276.0)
    assert d.binding_constraint == 'max_deflection'
    assert d.optimal_pressure_kpa == pytest.approx(119.16, abs=0.01)
    assert d.deflection_optimal_m == pytest.approx(0.35 * FEDA_SECTION_HEIGHT_M, rel=1e-9)


def test_ctis_minimum_binds_when_the_deflection_limit_is_loose():
    model = MobilityModel(limits=Limits(max_deflection_ratio=0.5))
    d = optimise(LIBRARY['dry_sand_lll'], F, 10.0, 276.0, model)
    assert d.binding_constraint == 'ctis_min'
    assert d.optimal_pressure_kpa == 100.0


def test_ctis_maximum_binds_on_firm_clay():
    # Heavy clay: sinkage ~ 0 at any pressure, so only the flexing loss counts: max pressure.
    d = optimise(LIBRARY['heavy_clay_wes_25'], F, 100.0, 276.0)
    assert d.binding_constraint == 'ctis_max' and d.optimal_pressure_kpa == 700.0
    assert d.compaction_optimal_n < 1.0


def test_soil_stress_limit_binds_below_the_ctis_maximum():
    model = MobilityModel(limits=Limits(max_stress_kpa=500.0))
    d = optimise(LIBRARY['heavy_clay_wes_25'], F, 100.0, 276.0, model)
    assert d.binding_constraint == 'max_soil_stress'
    assert d.soil_stress_optimal_kpa == pytest.approx(500.0, abs=1e-6)
    assert 276.0 < d.optimal_pressure_kpa < 700.0


def test_interior_optimum_on_firm_sand():
    d = optimise(LIBRARY['lete_sand'], F, 30.0, 276.0)
    assert d.interior and d.binding_constraint == 'none'
    p = d.optimal_pressure_kpa
    assert d.lower_bound_kpa + 1.0 < p < d.upper_bound_kpa - 1.0
    r = MODEL.curve(LIBRARY['lete_sand'], F, [p - 1.0, p, p + 1.0])['total_resistance_N']
    assert r[1] < r[0] and r[1] < r[2]


def test_unreachable_limits_are_an_error_naming_both():
    model = MobilityModel(limits=Limits(max_stress_kpa=200.0))
    with pytest.raises(ParameterError, match='speed_min_pressure.*max_soil_stress'):
        optimise(LIBRARY['dry_sand_lll'], F, 100.0, 276.0, model)


def test_unreachable_speed_is_an_error():
    with pytest.raises(ParameterError, match='speed_kmh = 130 is unreachable'):
        optimise(LIBRARY['dry_sand_lll'], F, 130.0)


# -- the speed advisory ----------------------------------------------------------------------
def test_max_safe_speed_is_consistent_with_p_min():
    table = SpeedTable()
    rng = np.random.default_rng(5)
    for _ in range(300):
        load = float(rng.uniform(5e3, 3e4))
        p = float(rng.uniform(30.0, 900.0))
        v, name = table.max_safe_speed_kmh(p, load)
        if name is None:
            assert v == 0.0 and p < table.min_pressure_kpa(0.0, load)
            continue
        # Every speed up to the advisory is allowed at p ...
        for speed in np.linspace(0.0, v, 7):
            assert table.min_pressure_kpa(speed, load) <= p * (1 + 1e-12)
        # ... and just above it p is below the minimum (re-inflation needed).
        if v < table.max_speed_kmh:
            assert table.min_pressure_kpa(v + 1e-6, load) > p


def test_optimum_never_below_p_min_and_its_advisory_covers_the_speed():
    rng = np.random.default_rng(11)
    soils = passable()
    for _ in range(40):
        soil = soils[rng.integers(len(soils))]
        load, speed = float(rng.uniform(8e3, 25e3)), float(rng.uniform(0.0, 105.0))
        d = optimise(soil, load, speed, 276.0)
        assert d.optimal_pressure_kpa >= SpeedTable().min_pressure_kpa(speed, load) - 1e-9
        assert d.max_safe_speed_optimal_kmh >= speed


def test_advisory_at_the_current_pressure():
    d = optimise(LIBRARY['dry_sand_lll'], F, 30.0, 120.0)
    assert d.max_safe_speed_current_kmh == 16.0          # 120 kPa: mud-sand-snow setting
    assert not d.current_admissible                      # below p_min(30 km/h) = 144.4


# -- the paper's law ------------------------------------------------------------------------
def test_paper_law_pressure_on_loose_sand_is_the_issue_value():
    # Issue 17: the paper's PID on loose sand settles at 109 kPa (deflection = sinkage).
    p = paper_law_pressure_kpa(LIBRARY['paper_loose_sand'], FEDA, F)
    assert p == pytest.approx(109.0, abs=0.5)
    ident = identify(LIBRARY['paper_loose_sand'], FEDA, p, F)
    assert ident.deflection_m == pytest.approx(ident.sinkage_m, rel=1e-6)


# -- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize('speed, match', [(math.nan, 'speed_kmh = nan is not finite'),
                                          (-1.0, 'speed_kmh = -1 is out of range'),
                                          (math.inf, 'speed_kmh = inf is not finite'),
                                          ('fast', 'speed_kmh has the wrong type')])
def test_bad_speed(speed, match):
    with pytest.raises(ParameterError, match=match):
        optimise(LIBRARY['dry_sand_lll'], F, speed)


@pytest.mark.parametrize('load', [math.nan, 0.0, -5.0])
def test_bad_load(load):
    with pytest.raises(ParameterError, match='load_n'):
        optimise(LIBRARY['dry_sand_lll'], load, 10.0)


def test_speed_table_must_be_monotone():
    with pytest.raises(ParameterError, match="not monotone: preset 'b' max_speed_kmh = 10"):
        SpeedTable(presets=(Preset('a', 100.0, 20.0), Preset('b', 150.0, 10.0)))
    with pytest.raises(ParameterError, match="not monotone: preset 'b' pressure_kpa = 90"):
        SpeedTable(presets=(Preset('a', 100.0, 10.0), Preset('b', 90.0, 20.0)))
    with pytest.raises(ParameterError, match='empty'):
        SpeedTable(presets=())
    with pytest.raises(ParameterError, match="Preset 'x'.max_speed_kmh = -3"):
        Preset('x', 100.0, -3.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'max_deflection_ratio': 0.0}, 'Limits.max_deflection_ratio = 0 is out of range'),
    ({'max_deflection_ratio': math.nan}, 'Limits.max_deflection_ratio = nan'),
    ({'max_stress_kpa': -1.0}, 'Limits.max_stress_kpa = -1.0'),
    ({'max_stress_kpa': math.nan}, 'Limits.max_stress_kpa = nan'),
    ({'section_height_m': 0.0}, 'Limits.section_height_m = 0'),
])
def test_bad_limits(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Limits(**kwargs)


def test_bad_model_parameters():
    with pytest.raises(ParameterError, match='FlexingLoss.pressure_exponent = 0.5'):
        FlexingLoss(pressure_exponent=0.5)
    with pytest.raises(ParameterError, match='Traction.slip = 0 is out of range'):
        Traction(slip=0.0)
    with pytest.raises(ParameterError, match='grid_points'):
        MobilityModel(grid_points=2)
    with pytest.raises(ParameterError, match='Ctis.pressure_min_kpa'):
        Limits(ctis=Ctis(pressure_min_kpa=800.0))


def test_current_pressure_outside_the_model_has_no_resistance_but_an_advisory():
    d = optimise(LIBRARY['dry_sand_lll'], F, 10.0, 60.0)
    assert math.isnan(d.resistance_current_n) and math.isnan(d.saving_n)
    assert d.as_dict()['resistance_current_n'] is None
    assert d.max_safe_speed_current_kmh == 0.0           # below every preset at this load


# -- limit changes: tighter or looser (the planner's guard) ----------------------------------
def test_compare_limits_names_each_changed_limit_and_its_direction():
    from tyre_soil_ros.core.mobility import compare_limits
    base = Limits()
    assert compare_limits(base, Limits()) == []
    tighter = Limits(ctis=Ctis(pressure_min_kpa=120.0, pressure_max_kpa=650.0),
                     max_deflection_ratio=0.3, max_stress_kpa=500.0)
    changes = {c.name: c for c in compare_limits(base, tighter)}
    assert sorted(changes) == ['ctis_max_kpa', 'ctis_min_kpa', 'max_deflection_m',
                               'max_stress_kpa']
    assert all(c.tightened for c in changes.values())
    assert changes['max_deflection_m'].old == pytest.approx(0.0762125)
    assert changes['max_stress_kpa'].text() == 'max_stress_kpa inf -> 500 (tightened)'
    assert not any(c.tightened for c in compare_limits(tighter, base))


@pytest.mark.parametrize('presets, tighter', [
    # Higher pressures everywhere, same speeds: tighter.
    ((('e', 70.0, 8.0), ('m', 90.0, 16.0), ('c', 150.0, 48.0), ('h', 280.0, 105.0)), True),
    # A setting's speed lowered (44 < v <= 48 now needs highway): tighter.
    ((('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 144.4, 44.0), ('h', 276.0, 105.0)), True),
    # Fewer settings, the slow ones dropped (every speed needs more): tighter.
    ((('c', 144.4, 48.0), ('h', 276.0, 105.0)), True),
    # The fastest speed lowered (100-105 km/h now unreachable): tighter.
    ((('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 144.4, 48.0), ('h', 276.0, 100.0)), True),
    # Cross-country allowed faster: looser between 48 and 60 km/h.
    ((('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 144.4, 60.0), ('h', 276.0, 105.0)), False),
    # The fastest speed raised: looser (105-120 km/h admissible now).
    ((('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 144.4, 48.0), ('h', 276.0, 120.0)), False),
    # One pressure lowered: looser.
    ((('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 130.0, 48.0), ('h', 276.0, 105.0)), False),
    # An extra slow setting below emergency: looser at 0-4 km/h.
    ((('x', 50.0, 4.0), ('e', 63.7, 8.0), ('m', 84.95, 16.0), ('c', 144.4, 48.0),
      ('h', 276.0, 105.0)), False),
])
def test_speed_table_tightened(presets, tighter):
    from tyre_soil_ros.core.mobility import speed_table_tightened
    old = SpeedTable(presets=(Preset('e', 63.7, 8.0), Preset('m', 84.9, 16.0),
                              Preset('c', 144.4, 48.0), Preset('h', 276.0, 105.0)))
    new = SpeedTable(presets=tuple(Preset(*p) for p in presets))
    assert speed_table_tightened(old, new) is tighter
    # Brute force over speeds: tighter means p_min never lower where both tables apply and
    # no speed reachable that was not.
    worst = min(new.min_pressure_kpa(v, F) - old.min_pressure_kpa(v, F)
                for v in np.linspace(0.0, min(new.max_speed_kmh, old.max_speed_kmh), 2001))
    assert (worst >= 0.0 and new.max_speed_kmh <= old.max_speed_kmh) is tighter


def test_speed_table_with_another_load_rating_counts_as_loosened():
    from tyre_soil_ros.core.mobility import speed_table_tightened
    other = SpeedTable(rating=LoadRating(exponent=0.585))
    assert not speed_table_tightened(SpeedTable(), other)


def test_admissible_interval_and_reachability():
    from tyre_soil_ros.core.mobility import admissible_interval, check_reachable
    lo, lo_name, hi, hi_name = admissible_interval(MODEL, F, 30.0)
    assert (lo, lo_name, hi, hi_name) == (pytest.approx(144.369, abs=1e-3),
                                          'speed_min_pressure', 700.0, 'ctis_max')
    assert admissible_interval(MODEL, F, 10.0)[:2] == (pytest.approx(119.16, abs=0.01),
                                                       'max_deflection')
    check_reachable(MODEL, F)
    tight = MobilityModel(limits=Limits(max_stress_kpa=300.0))
    admissible_interval(tight, F, 30.0)                 # 231 kPa at 144 kPa: fine
    with pytest.raises(ParameterError, match='admissible_interval: the limits leave no '
                                             'admissible pressure: speed_min_pressure'):
        check_reachable(tight, F)                       # highway: 358 kPa at 276 kPa
    with pytest.raises(ParameterError, match='speed_kmh = nan is not finite'):
        admissible_interval(MODEL, F, math.nan)


def test_bekker_soil_has_the_estimated_modulus_at_any_width():
    from tyre_soil_ros.core.mobility import bekker_soil
    sand = LIBRARY['dry_sand_lll']
    k = sand.modulus(FEDA.width_m)
    soil = bekker_soil(k, sand.n, sand)
    assert soil.modulus(0.2) == soil.modulus(0.5) == k and soil.n == sand.n
    # The decision on the estimate equals the decision on the profile (same tyre width).
    a, b = optimise(sand, F, 30.0, 276.0), optimise(soil, F, 30.0, 276.0)
    assert a.optimal_pressure_kpa == b.optimal_pressure_kpa
    assert a.resistance_optimal_n == pytest.approx(b.resistance_optimal_n, rel=1e-12)


def test_optimum_interval_holds_the_true_optimum_and_narrows_with_the_accuracy():
    """The planner's tolerance from a stated sinkage accuracy: the interval contains the true
    soil's optimum (the true law is in the set), shrinks to it as the accuracy goes to 0 and
    grows with it; on dense sand at 15 km/h, 10 % gives about 138.9-172.1 kPa around
    150.6 kPa; a law within the accuracy has its optimum inside, one outside may not."""
    soil = LIBRARY['paper_dense_sand']
    model = planner_defaults_model()
    p_true = optimise(soil, F, 15.0, None, model).optimal_pressure_kpa
    wide = optimum_interval(soil, F, 15.0, model, 0.10, n_points=61)
    narrow = optimum_interval(soil, F, 15.0, model, 0.02, n_points=61)
    tiny = optimum_interval(soil, F, 15.0, model, 1e-4, n_points=61)
    assert wide[0] < narrow[0] <= p_true <= narrow[1] < wide[1]
    assert tiny == pytest.approx((p_true, p_true), rel=2e-3)
    assert p_true == pytest.approx(150.6, abs=0.1)
    assert wide == pytest.approx((138.9, 172.1), abs=0.5)
    with pytest.raises(ParameterError, match='optimum_interval.accuracy'):
        optimum_interval(soil, F, 15.0, model, 0.0)


def planner_defaults_model():
    from tyre_soil_ros.schemas.planner import build_model, SCHEMA
    return build_model({p.name: p.default for p in SCHEMA})
