"""Offline vehicle drive: a route driven passive, adaptive, and adaptive with preview.

ROS-free. :func:`drive` steps the scripted drive of a :class:`~tyre_soil_ros.core.route.Route`
at ``dt_s`` with a :class:`~tyre_soil_ros.core.vehicle.Vehicle`:

* **Wheels** are quasi-static: at every step each wheel's resistance R = Rc + Rf, sinkage
  and deflection are the mobility model's (``core.mobility.MobilityModel.curve``) at its
  tyre pressure, on the soil under it (its axle's route position) and under its load (the
  static loads with the longitudinal transfer of the route's acceleration,
  ``Vehicle.wheel_loads``) [assumption: the wheel's vertical dynamics, seconds at most
  (doc/model.md §6), are fast against the minutes of the CTIS; the per-wheel dynamic
  plant runs in the simulator node].
* **Pressures** follow the setpoints through each tyre's CTIS lag (``core.plant.Ctis``,
  tau = 5 s), at the rates the shared compressor grants (``core.compressor``; the brakes
  take ``brake_air_lps`` of free air from the reserve while the vehicle decelerates). Every
  tyre starts at its passive pressure.
* **Modes**: ``passive`` holds every tyre at the rated pressure of its static load
  (``core.mobility.LoadRating``: 276 kPa at 16 929 N, the FEDA's highway setting)
  [assumption: how a fleet inflates without a CTIS]; ``adaptive`` runs the
  :class:`~tyre_soil_ros.core.vehicle_planner.VehiclePlanner` every ``decision_period_s``
  with each wheel's own soil estimate, no map; ``preview`` adds the :class:`SoilMap` the
  front axle writes.
* **Estimates**: every wheel's soil estimate is the true soil under it (the shipped
  estimator's accuracy is in doc/estimator.md) [assumption: perfect estimates, so the
  modes differ only by their decisions].

:func:`compare` runs the three modes and returns the figures ``tyre-soil vehicle`` prints:
energy per km (the work against the motion resistance of all wheels per km of route), the
saving of adaptive against passive, and the preview gain on the last axle (its energy, mean
resistance and sinkage, over the whole route and over the ``window_m`` metres after each
soil change, with and without preview).
"""

from dataclasses import dataclass
import math

import numpy as np

from .compressor import Compressor, demand_kpa_per_s, step_pressure
from .errors import ParameterError
from .mobility import LoadRating, MobilityModel
from .params import check
from .plant import Ctis
from .vehicle_planner import PlannerConfig, SoilMap, VehiclePlanner

MODES = ('passive', 'adaptive', 'preview')
KMH = 3.6


@dataclass(frozen=True)
class DriveConfig:
    """``dt_s``: step; ``decision_period_s``: the planner's period (as the planner node's
    0.1 s; one below dt decides at every step); ``window_m``: the stretch after each soil
    change the preview gain is measured over; ``ctis``: the valve lag and range of every
    tyre."""

    dt_s: float = 0.1
    decision_period_s: float = 0.1
    window_m: float = 50.0
    ctis: Ctis = Ctis()

    def __post_init__(self):
        check('DriveConfig', 'dt_s', self.dt_s, 0.0, 10.0, low_open=True)
        check('DriveConfig', 'decision_period_s', self.decision_period_s, 0.0, 600.0,
              low_open=True)
        check('DriveConfig', 'window_m', self.window_m, 0.0, 1e5, low_open=True)


@dataclass
class DriveResult:
    """A drive's logs: arrays against ``time_s`` (per wheel: dicts of arrays)."""

    mode: str
    time_s: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray
    acceleration_mps2: np.ndarray
    reserve_kpa: np.ndarray
    max_safe_speed_kmh: np.ndarray
    pressure_kpa: dict
    setpoint_kpa: dict
    p_min_kpa: dict
    resistance_n: dict
    sinkage_m: dict
    load_n: dict
    soil: dict
    decision_s: np.ndarray

    def energy_j(self, wheels=None):
        """Work against the motion resistance of ``wheels`` (default all), J."""
        wheels = list(self.resistance_n) if wheels is None else wheels
        dt = np.diff(self.time_s, prepend=self.time_s[0])
        return float(sum(np.sum(self.resistance_n[w] * self.speed_mps * dt) for w in wheels))

    def below_p_min_s(self):
        """Time any wheel's pressure was more than 1 kPa below its p_min at the measured
        speed, s."""
        dt = np.diff(self.time_s, prepend=self.time_s[0])
        low = np.zeros(self.time_s.size, dtype=bool)
        for w in self.pressure_kpa:
            low |= self.pressure_kpa[w] < self.p_min_kpa[w] - 1.0
        return float(np.sum(dt[low]))


def passive_pressures(vehicle, model=None):
    """wheel -> the rated pressure of its static load (kPa), clamped to the CTIS range."""
    model = MobilityModel() if model is None else model
    rating = model.rating if model.rating else LoadRating()
    ctis = model.limits.ctis
    return {w: ctis.clamp(rating.pressure_kpa(f)) for w, f in vehicle.wheel_loads().items()}


def drive(vehicle, route, library, mode='preview', model=None, config=None,
          planner_config=None):
    """Drive ``route`` with ``vehicle`` in ``mode`` (MODES); returns a :class:`DriveResult`.
    ``library``: the soil library (name -> Soil) the route's names refer to."""
    if mode not in MODES:
        raise ParameterError(f'drive: mode = {mode!r}; expected one of ' + ', '.join(MODES))
    model = MobilityModel() if model is None else model
    config = DriveConfig() if config is None else config
    base = PlannerConfig() if planner_config is None else planner_config
    pcfg = PlannerConfig(**{**base.__dict__, 'preview': mode == 'preview'})
    planner = VehiclePlanner(vehicle, model, pcfg)
    compressor = Compressor(vehicle.compressor, vehicle.tyre_volumes())
    soil_map = SoilMap() if mode == 'preview' else None
    table = model.limits.speed_table
    wheels = vehicle.wheels
    front = [w for w in wheels if vehicle.offset_m(w) == 0.0]
    times, distances, speeds, accels = route.sample(config.dt_s)
    n = times.size
    pressure = passive_pressures(vehicle, model)
    setpoint = dict(pressure)
    logs = {key: {w: np.empty(n) for w in wheels}
            for key in ('pressure', 'setpoint', 'p_min', 'resistance', 'sinkage', 'load')}
    soil_log = {w: [] for w in wheels}
    reserve = np.empty(n)
    advisory = np.empty(n)
    decision_s = []
    next_decision = 0.0
    loads_cache = {}
    brake = vehicle.compressor.brake_air_lps / 1000.0
    for k in range(n):
        t, s, v, a = times[k], distances[k], speeds[k], accels[k]
        loads = loads_cache.get(a)
        if loads is None:
            loads = loads_cache[a] = vehicle.wheel_loads(a)
        soils = {w: library[route.soil_at(s - vehicle.offset_m(w))] for w in wheels}
        if soil_map is not None:
            for w in front[:1]:
                soil_map.record(s, soils[w])
            soil_map.forget_before(s - vehicle.wheelbase_m)
        if mode != 'passive' and t >= next_decision - 1e-9:
            decision = planner.decide(v, pressure, soils, loads, s, soil_map,
                                      compressor.reserve_kpa)
            setpoint = dict(decision.setpoints_kpa)
            decision_s.append(decision.decision_s)
            next_decision += config.decision_period_s
        v_kmh = min(v * KMH, table.max_speed_kmh)
        curves = {}
        for w in wheels:
            key = (soils[w].name, loads[w], pressure[w])
            c = curves.get(key)
            if c is None:
                c = curves[key] = model.curve(soils[w], loads[w], [pressure[w]])
            logs['pressure'][w][k] = pressure[w]
            logs['setpoint'][w][k] = setpoint[w]
            logs['p_min'][w][k] = table.min_pressure_kpa(v_kmh, loads[w])
            logs['resistance'][w][k] = c['total_resistance_N'][0]
            logs['sinkage'][w][k] = c['sinkage_m'][0]
            logs['load'][w][k] = loads[w]
            soil_log[w].append(soils[w].name)
        reserve[k] = compressor.reserve_kpa
        advisory[k] = min(table.max_safe_speed_kmh(pressure[w], loads[w])[0] for w in wheels)
        if k + 1 < n and mode != 'passive':
            dt = times[k + 1] - t
            demands = {w: demand_kpa_per_s(pressure[w], setpoint[w], dt, config.ctis)
                       for w in wheels}
            granted = compressor.step(dt, demands, brake if a < 0.0 else 0.0).rates_kpa_per_s
            pressure = {w: step_pressure(pressure[w], setpoint[w], dt, config.ctis,
                                         granted[w]) for w in wheels}
        elif k + 1 < n:
            compressor.step(times[k + 1] - t, {}, brake if a < 0.0 else 0.0)
    return DriveResult(mode, times, distances, speeds, accels, reserve, advisory,
                       logs['pressure'], logs['setpoint'], logs['p_min'], logs['resistance'],
                       logs['sinkage'], logs['load'],
                       {w: np.array(v) for w, v in soil_log.items()}, np.array(decision_s))


def _window_mask(result, route, offset, window_m):
    """Steps where a wheel ``offset`` behind the front is within ``window_m`` after a soil
    change."""
    position = result.distance_m - offset
    mask = np.zeros(position.size, dtype=bool)
    for d, _ in route.boundaries():
        mask |= (position >= d) & (position < d + window_m)
    return mask


def _mean(values):
    """Mean, or 0.0 for no values (a route without soil changes)."""
    return float(np.mean(values)) if values.size else 0.0


def compare(vehicle, route, library, model=None, config=None, planner_config=None):
    """The three drives and their figures (JSON-ready dict; module docstring)."""
    config = DriveConfig() if config is None else config
    runs = {m: drive(vehicle, route, library, m, model, config, planner_config)
            for m in MODES}
    km = route.length_m / 1000.0
    last = vehicle.axles[-1]
    rear = list(last.wheels)
    out = {'vehicle': vehicle.name, 'route': route.name, 'length_m': route.length_m,
           'duration_s': route.duration_s, 'dt_s': config.dt_s,
           'decision_period_s': config.decision_period_s, 'modes': {}}
    for mode, r in runs.items():
        mask = _window_mask(r, route, last.position_m, config.window_m)
        rear_r = sum(r.resistance_n[w] for w in rear)
        rear_z = np.max([r.sinkage_m[w] for w in rear], axis=0)
        by_axle = {a.name: r.energy_j(list(a.wheels)) / 1e3 / km for a in vehicle.axles}
        out['modes'][mode] = {
            'energy_kj_per_km': r.energy_j() / 1e3 / km,
            'energy_kj_per_km_by_axle': by_axle,
            'rear_axle_energy_kj': r.energy_j(rear) / 1e3,
            'rear_axle_mean_resistance_n': float(np.mean(rear_r)),
            'rear_axle_mean_resistance_after_changes_n': _mean(rear_r[mask]),
            'rear_axle_mean_sinkage_after_changes_mm': _mean(1e3 * rear_z[mask]),
            'rear_axle_peak_sinkage_mm': float(1e3 * np.max(rear_z)),
            'final_reserve_kpa': float(r.reserve_kpa[-1]),
            'min_reserve_kpa': float(np.min(r.reserve_kpa)),
            'time_below_p_min_s': r.below_p_min_s(),
            'decision_ms_median': float(1e3 * np.median(r.decision_s)) if r.decision_s.size
            else None,
            'decisions': int(r.decision_s.size),
        }
    m = out['modes']
    passive, adaptive, preview = m['passive'], m['adaptive'], m['preview']
    out['saving_adaptive_vs_passive'] = 1.0 - adaptive['energy_kj_per_km'] / passive[
        'energy_kj_per_km']
    out['saving_preview_vs_passive'] = 1.0 - preview['energy_kj_per_km'] / passive[
        'energy_kj_per_km']
    out['preview_gain'] = {
        'rear_axle': last.name,
        'energy_kj': adaptive['rear_axle_energy_kj'] - preview['rear_axle_energy_kj'],
        'energy_fraction': 1.0 - preview['rear_axle_energy_kj']
        / adaptive['rear_axle_energy_kj'],
        'mean_resistance_after_changes_n':
            adaptive['rear_axle_mean_resistance_after_changes_n']
            - preview['rear_axle_mean_resistance_after_changes_n'],
        'mean_sinkage_after_changes_mm':
            adaptive['rear_axle_mean_sinkage_after_changes_mm']
            - preview['rear_axle_mean_sinkage_after_changes_mm'],
        'window_m': config.window_m,
    }
    if not all(math.isfinite(v['energy_kj_per_km']) for v in m.values()):
        raise ParameterError('compare: a drive gave a non-finite energy')
    return out, runs
