"""The shared air supply (core/compressor.py): the flow-to-rate conversion, two wheels
inflating at once each getting half the flow, brake priority (no inflation below the
reserve threshold), deflation without the compressor, the reserve's closed forms."""

import math

import pytest

from tyre_soil_ros.core.compressor import (Compressor, CompressorConfig, demand_kpa_per_s,
                                           FEDA_AIR_VOLUME_M3, flow_m3_per_s, P_ATM_KPA,
                                           rate_kpa_per_s, share, step_pressure,
                                           tyre_air_volume_m3)
from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.plant import Ctis

V = FEDA_AIR_VOLUME_M3
CFG = CompressorConfig(reserve_initial_kpa=800.0)
Q = CFG.flow_m3_per_s
FOUR = {w: V for w in ('fl', 'fr', 'rl', 'rr')}
BIG = 1e3          # kPa/s: more than the compressor can give


def test_feda_air_volume_and_conversion():
    # Torus of elliptical section: 2 pi (r_rim + h/2) (pi/4) b h.
    b, h, d = 0.335, 0.65 * 0.335, 22.5 * 0.0254
    assert V == pytest.approx(2 * math.pi * (d / 2 + h / 2) * math.pi / 4 * b * h, rel=1e-12)
    assert V == pytest.approx(0.142, abs=5e-4)
    assert tyre_air_volume_m3(b, h, d) == V
    # dp/dt = p_atm Q / V (isothermal ideal gas) and its inverse.
    assert rate_kpa_per_s(1e-3, 0.1) == pytest.approx(P_ATM_KPA * 1e-2)
    assert flow_m3_per_s(rate_kpa_per_s(2e-3, V), V) == pytest.approx(2e-3)
    # The default flow: four FEDA tyres from cross-country 144 to highway 276 kPa in
    # minutes (the sizing of the module docstring: 2.9 min).
    minutes = (276.0 - 144.37) / CFG.inflation_rate_kpa_per_s(V, 4) / 60.0
    assert 2.5 < minutes < 3.2


def test_two_wheels_inflating_at_once_each_get_half():
    c = Compressor(CFG, FOUR)
    rates, flows = c.allocate({'fl': BIG, 'fr': BIG, 'rl': 0.0, 'rr': -BIG})
    assert flows['fl'] == flows['fr'] == pytest.approx(Q / 2, rel=1e-12)
    assert rates['fl'] == rates['fr'] == pytest.approx(rate_kpa_per_s(Q / 2, V), rel=1e-12)
    assert rates['rl'] == 0.0
    assert rates['rr'] == -CFG.deflation_rate_kpa_per_s       # venting: not from the flow
    alone, _ = c.allocate({'fl': BIG})
    assert alone['fl'] == pytest.approx(2 * rates['fl'], rel=1e-12)
    four, _ = c.allocate({w: BIG for w in FOUR})
    assert all(r == pytest.approx(rate_kpa_per_s(Q / 4, V)) for r in four.values())
    assert c.reserve_kpa == 800.0                                # allocate keeps the state


def test_a_small_demand_leaves_the_rest_to_the_others():
    c = Compressor(CFG, FOUR)
    small = 0.1 * rate_kpa_per_s(Q, V)
    rates, flows = c.allocate({'fl': small, 'fr': BIG, 'rl': BIG})
    assert rates['fl'] == pytest.approx(small, rel=1e-12)
    assert flows['fr'] == flows['rl'] == pytest.approx((Q - flows['fl']) / 2, rel=1e-12)
    assert sum(flows.values()) == pytest.approx(Q, rel=1e-12)
    assert share({'a': 1.0, 'b': 5.0, 'c': 0.0}, 4.0) == {'a': 1.0, 'b': 3.0, 'c': 0.0}


def test_no_inflation_while_the_reserve_is_below_the_threshold():
    cfg = CompressorConfig(reserve_initial_kpa=500.0, brake_air_lps=0.0)
    c = Compressor(cfg, FOUR)
    assert c.brake_priority
    step = c.step(1.0, {'fl': BIG, 'fr': BIG, 'rl': -BIG})
    assert step.brake_priority and step.rates_kpa_per_s['fl'] == 0.0
    assert step.rates_kpa_per_s['fr'] == 0.0
    assert step.rates_kpa_per_s['rl'] == -cfg.deflation_rate_kpa_per_s   # venting still works
    # The whole flow charges the reserve: dp_r/dt = p_atm Q / V_r.
    charge = P_ATM_KPA * cfg.flow_m3_per_s / cfg.reserve_volume_m3
    assert c.reserve_kpa == pytest.approx(500.0 + charge, rel=1e-12)
    # It reaches the threshold after (586 - 500) / charge s; then the tyres get the flow.
    t_threshold = (cfg.reserve_threshold_kpa - 500.0) / charge
    t, dt = 1.0, 0.01
    while c.brake_priority:
        assert c.step(dt, {'fl': BIG}).rates_kpa_per_s['fl'] == 0.0
        t += dt
    assert t == pytest.approx(t_threshold, abs=dt)
    step = c.step(dt, {'fl': BIG})
    assert step.rates_kpa_per_s['fl'] == pytest.approx(rate_kpa_per_s(cfg.flow_m3_per_s, V))
    assert step.to_reserve_m3_per_s == pytest.approx(0.0, abs=1e-15)


def test_the_reserve_feeds_the_brakes_and_stops_at_cut_out():
    cfg = CompressorConfig(reserve_initial_kpa=700.0)
    c = Compressor(cfg, FOUR)
    use = 2.0 * cfg.flow_m3_per_s                    # brakes take twice the delivery
    c.step(1.0, {}, use)
    assert c.reserve_kpa == pytest.approx(
        700.0 - P_ATM_KPA * (use - cfg.flow_m3_per_s) / cfg.reserve_volume_m3, rel=1e-12)
    for _ in range(1000):
        c.step(1.0, {})
    assert c.reserve_kpa == cfg.reserve_max_kpa
    # The brakes draining it below the threshold stop the inflation.
    while not c.brake_priority:
        c.step(0.5, {}, 10 * cfg.flow_m3_per_s)
    assert c.step(0.1, {'rr': BIG}).rates_kpa_per_s['rr'] == 0.0


def test_step_pressure_follows_the_granted_rate_and_the_lag():
    ctis = Ctis()
    dt = 0.1
    # Far from the setpoint the grant limits; near it the lag (tau = 5 s) does.
    p = step_pressure(150.0, 300.0, dt, ctis, 0.5)
    assert p == pytest.approx(150.0 + 0.05, rel=1e-12)
    near = step_pressure(299.9, 300.0, dt, ctis, 5.0)
    assert near == pytest.approx(300.0 - 0.1 * math.exp(-dt / 5.0), rel=1e-12)
    assert demand_kpa_per_s(200.0, 100.0, dt, ctis) < 0.0
    assert step_pressure(200.0, 100.0, dt, ctis, -2.0) == pytest.approx(199.8)
    assert step_pressure(200.0, 100.0, dt, ctis, 3.0) == 200.0     # no grant to vent
    # Four tyres on the default flow: 144 -> 276 kPa in the minutes of the sizing.
    c = Compressor(CFG, FOUR)
    pressures = {w: 144.37 for w in FOUR}
    t = 0.0
    while min(pressures.values()) < 270.0:
        demands = {w: demand_kpa_per_s(p, 276.0, dt, ctis) for w, p in pressures.items()}
        grant = c.step(dt, demands).rates_kpa_per_s
        pressures = {w: step_pressure(p, 276.0, dt, ctis, grant[w])
                     for w, p in pressures.items()}
        t += dt
    linear = (270.0 - 144.37) / CFG.inflation_rate_kpa_per_s(V, 4)
    assert linear <= t <= linear + 30.0


def test_bad_input():
    with pytest.raises(ParameterError, match='flow_lpm'):
        CompressorConfig(flow_lpm=-1.0)
    with pytest.raises(ParameterError, match='reserve_threshold_kpa'):
        CompressorConfig(reserve_threshold_kpa=900.0, reserve_max_kpa=862.0)
    c = Compressor(CFG, FOUR)
    with pytest.raises(ParameterError, match="unknown wheel 'xx'"):
        c.allocate({'xx': 1.0})
    with pytest.raises(ParameterError, match='not finite'):
        c.allocate({'fl': math.nan})
    with pytest.raises(ParameterError, match='dt'):
        c.step(0.0, {})
    with pytest.raises(ParameterError, match='wheels'):
        CFG.inflation_rate_kpa_per_s(V, 0)
