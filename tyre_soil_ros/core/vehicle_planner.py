"""The vehicle-level decision: per-axle (or per-wheel) pressure setpoints, a speed advisory
for the whole vehicle, and preview from the front axle.

ROS-free. :class:`VehiclePlanner` decides for every CTIS channel of a
:class:`~tyre_soil_ros.core.vehicle.Vehicle` (an axle's wheels with ``per_axle``, one wheel
with ``per_wheel``; ``Vehicle.pressure_groups``):

1. **Limits.** The channel's admissible interval is the intersection of its wheels'
   (``core.mobility.admissible_interval`` at each wheel's load and the decision speed:
   measured + ``speed_margin_kmh``, capped at the speed table's fastest setting, as the
   single-wheel planner does). The setpoint never leaves it, so no wheel is ever commanded
   below its p_min(v) or past its deflection limit.
2. **Target.** The pressure minimising the channel's motion resistance, the sum of its
   wheels' R = Rc + Rf (``core.mobility``) on each wheel's own soil estimate and load. The
   channels are independent in R, so the vehicle's total resistance is least when each
   channel's is. Before a wheel has a soil estimate the channel holds its pressure
   (clamped into the interval); after its estimate was dropped (the estimator restarted its
   fit on a new soil) it holds the pressure it was given to hold, the caller's last
   setpoint (binding ``held``), not the tyre's pressure, which lags the setpoint.
3. **Preview** (``preview``). The front axle's estimates are kept by route distance in a
   :class:`SoilMap`. A channel ``offset`` behind the front at route distance
   d - offset looks up the next soil change the map holds ahead of it (the front has
   driven over it). Its lead time is the pressure change to that soil's optimum at the
   CTIS's rate (venting: the compressor config's deflation rate; inflating: the
   compressor's flow shared by the wheels of the channel) plus ``preview_margin_s``
   (default 5 s, the CTIS lag's time constant, ``core.plant.Ctis`` [assumption]). When
   the change is nearer than the lead time (distance / speed), the channel's target becomes
   the new soil's optimum, still clamped into the interval of the present speed and
   load, so the change starts before the wheels reach the new soil.
4. **Compressor budget** (``compressor_budget``). Inflations share one compressor
   (``core.compressor``). (a) A rise the limits demand (the lower bound above the tyre's
   pressure: p_min(v) or the deflection limit) comes first: while one is pending, no
   channel starts an inflation that only saves resistance, so the whole flow goes to the
   safety rise. (b) An inflation that saves resistance is not started when the map
   shows a soil ahead whose optimum is lower and the compressor cannot finish the rise
   before the channel gets there (the air would be vented again). (c) While the reserve is
   below its brake-priority threshold an inflation cannot be delivered; it is still
   planned (the CTIS starts when the reserve recovers) and flagged. Rule (b) looks ahead
   in the map, so it acts only with ``preview`` on.
5. **Speed advisory.** Each channel's highest safe speed at its measured pressure (the
   speed table at each wheel's load, ``advisory_tolerance_kpa`` as the single-wheel
   planner), and the vehicle's: the lowest of its channels'.

Optimum cache: the optimum for a (soil, load, speed) is cached with the load rounded to
1 N and the speed to 0.001 km/h (``cache_size`` entries, least recently used dropped); the
interval is computed exactly every time and the cached optimum is clamped into it, so the
rounding cannot move a setpoint past a limit.
"""

from bisect import bisect_right
from collections import OrderedDict
from dataclasses import dataclass, field
import math
import time

import numpy as np
from scipy.optimize import minimize_scalar

from .compressor import CompressorConfig
from .errors import ParameterError
from .mobility import admissible_interval, MobilityModel, optimise
from .params import check, Soil
from .vehicle import Vehicle

KMH = 3.6


@dataclass(frozen=True)
class PlannerConfig:
    """The vehicle planner's settings (module docstring). ``soil_tolerance``: the relative
    change of k or n at which the :class:`SoilMap` records a new soil [assumption 5 %]."""

    speed_margin_kmh: float = 5.0
    advisory_tolerance_kpa: float = 3.0
    preview: bool = True
    preview_margin_s: float = 5.0
    compressor_budget: bool = True
    deadband_kpa: float = 1.0
    cache_size: int = 256

    def __post_init__(self):
        check('PlannerConfig', 'speed_margin_kmh', self.speed_margin_kmh, 0.0, 100.0)
        check('PlannerConfig', 'advisory_tolerance_kpa', self.advisory_tolerance_kpa, 0.0,
              50.0)
        check('PlannerConfig', 'preview_margin_s', self.preview_margin_s, 0.0, 600.0)
        check('PlannerConfig', 'deadband_kpa', self.deadband_kpa, 0.0, 100.0)
        if not isinstance(self.cache_size, int) or self.cache_size < 0:
            raise ParameterError(f'PlannerConfig.cache_size = {self.cache_size!r}; expected '
                                 'an integer >= 0')


def soil_key(soil):
    """(n, modulus at 1 m width (kc + kphi), kc) of a soil: what R(p) depends on."""
    return (soil.n, soil.kc + soil.kphi, soil.kc)


def same_soil(a, b, tolerance=0.05):
    """True when two soils differ by less than ``tolerance`` (relative) in n, kc and kphi."""
    if a is b:
        return True
    for x, y in ((a.n, b.n), (a.kc, b.kc), (a.kphi, b.kphi)):
        scale = max(abs(x), abs(y))
        if scale > 0.0 and abs(x - y) > tolerance * scale:
            return False
    return True


class SoilMap:
    """Soil estimates by route distance, recorded by the front axle (its distance as the
    route gives it, increasing). A new entry is kept only where the soil changes by more
    than ``tolerance`` (relative, :func:`same_soil`); :meth:`soil_at` is the last entry at
    or before a distance, up to the furthest distance recorded (``covered_m``).
    """

    def __init__(self, tolerance=0.05):
        self.tolerance = check('SoilMap', 'tolerance', tolerance, 0.0, 10.0)
        self._distances = []
        self._soils = []
        self.covered_m = -math.inf
        self.ignored = 0                    # records behind the covered distance

    def __len__(self):
        return len(self._distances)

    def record(self, distance_m, soil: Soil):
        """The front axle estimated ``soil`` at route distance ``distance_m``."""
        d = check('SoilMap', 'distance_m', distance_m)
        if not isinstance(soil, Soil):
            raise ParameterError(f'SoilMap.record: soil must be a Soil, got '
                                 f'{type(soil).__name__}')
        if d < self.covered_m:
            self.ignored += 1
            return
        if not self._soils or not same_soil(self._soils[-1], soil, self.tolerance):
            self._distances.append(d)
            self._soils.append(soil)
        self.covered_m = d

    def soil_at(self, distance_m):
        """The soil recorded at a distance, None outside what the map covers."""
        if distance_m > self.covered_m:
            return None
        i = bisect_right(self._distances, distance_m) - 1
        return self._soils[i] if i >= 0 else None

    def next_change(self, distance_m, until_m=None):
        """(distance, soil) of the first recorded change after ``distance_m`` (up to
        ``until_m``, default the covered distance), or None."""
        end = self.covered_m if until_m is None else min(until_m, self.covered_m)
        i = bisect_right(self._distances, distance_m)
        if i < len(self._distances) and self._distances[i] <= end:
            return self._distances[i], self._soils[i]
        return None

    def forget_before(self, distance_m):
        """Drop the entries no channel can need (those before the one covering
        ``distance_m``, the last axle's distance)."""
        i = bisect_right(self._distances, distance_m) - 1
        if i > 0:
            del self._distances[:i]
            del self._soils[:i]

    def entries(self):
        """[(distance m, soil name)] of the map."""
        return [(d, s.name) for d, s in zip(self._distances, self._soils)]


@dataclass(frozen=True)
class GroupDecision:
    """One CTIS channel's decision (pressures kPa, forces N, speeds km/h, times s).

    ``binding``: the constraint at the target (``core.mobility`` names, or 'none',
    'no_estimate', 'compressor_budget', 'safety_first'); ``preview``: the target is the
    upcoming soil's (``preview_soil``, ``preview_distance_m``, ``time_to_change_s``,
    ``lead_time_s``); ``brake_priority``: an inflation is planned the reserve cannot feed
    yet."""

    group: str
    wheels: tuple
    setpoint_kpa: float
    measured_kpa: float
    optimum_kpa: float
    lower_kpa: float
    upper_kpa: float
    lower_constraint: str
    binding: str
    resistance_current_n: float
    resistance_setpoint_n: float
    sinkage_setpoint_m: float
    max_safe_speed_kmh: float
    preview: bool = False
    preview_soil: str = ''
    preview_distance_m: float = math.nan
    time_to_change_s: float = math.nan
    lead_time_s: float = math.nan
    safety_inflation: bool = False
    brake_priority: bool = False

    def as_dict(self):
        """Plain dict (JSON-ready; NaN as None), e.g. for /diagnostics."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else
                    list(v) if isinstance(v, tuple) else v)
                for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class VehicleDecision:
    """The vehicle's decision: every channel's, the per-wheel setpoints (kPa), the speed
    advisory (km/h, the lowest channel's, and which), the total resistance (N) at the
    measured pressures and at the setpoints, the decision speed (km/h) and the time the
    decision took (s, wall clock)."""

    groups: dict
    setpoints_kpa: dict
    max_safe_speed_kmh: float
    limiting_group: str
    resistance_current_n: float
    resistance_setpoint_n: float
    decision_speed_kmh: float
    decision_s: float = 0.0
    notes: tuple = field(default_factory=tuple)

    def as_dict(self):
        """Plain dict (JSON-ready; NaN as None), every channel's with it."""
        out = {k: (None if isinstance(v, float) and math.isnan(v) else v)
               for k, v in self.__dict__.items() if k != 'groups'}
        out['notes'] = list(self.notes)
        out['groups'] = {g: d.as_dict() for g, d in self.groups.items()}
        return out


class VehiclePlanner:
    """Per-channel setpoints for a vehicle; see the module docstring.

    ``model``: the mobility model of every wheel (default ``MobilityModel()``: the FEDA
    with its limits); ``compressor``: the air supply the budget and the lead time use
    (default: the vehicle's).
    """

    def __init__(self, vehicle: Vehicle, model: MobilityModel = None,
                 config: PlannerConfig = None, compressor: CompressorConfig = None):
        if not isinstance(vehicle, Vehicle):
            raise ParameterError(f'VehiclePlanner: vehicle must be a Vehicle, got '
                                 f'{type(vehicle).__name__}')
        self.vehicle = vehicle
        self.model = MobilityModel() if model is None else model
        self.config = PlannerConfig() if config is None else config
        self.compressor = vehicle.compressor if compressor is None else compressor
        self.groups = vehicle.pressure_groups()
        self.offsets = {g: vehicle.group_offset_m(g) for g in self.groups}
        self._cache = OrderedDict()
        self.cache_hits = 0
        self.cache_misses = 0

    # -- pieces ---------------------------------------------------------------------------
    def decision_speed_kmh(self, speed_mps):
        """Measured speed + margin, capped at the speed table's fastest setting."""
        table = self.model.limits.speed_table
        v = check('VehiclePlanner', 'speed_mps', speed_mps, 0.0, 1000.0)
        return min(v * KMH + self.config.speed_margin_kmh, table.max_speed_kmh)

    def interval(self, wheels, loads, v_kmh):
        """(lo, lo constraint, hi, hi constraint) of a channel: its wheels' intersection.
        ParameterError when they leave no pressure."""
        lo, lo_name, hi, hi_name = -math.inf, '', math.inf, ''
        for load in sorted({loads[w] for w in wheels}):
            a, a_name, b, b_name = admissible_interval(self.model, load, v_kmh)
            if a > lo:
                lo, lo_name = a, a_name
            if b < hi:
                hi, hi_name = b, b_name
        if lo > hi:
            raise ParameterError(f'VehiclePlanner: the wheels {", ".join(wheels)} leave no '
                                 f'admissible pressure: {lo_name} >= {lo:.1f} kPa but '
                                 f'{hi_name} <= {hi:.1f} kPa')
        return lo, lo_name, hi, hi_name

    def _single(self, soil, load, v_kmh):
        """(optimum kPa, binding) of one wheel, cached (module docstring)."""
        key = (soil_key(soil), round(load), round(v_kmh, 3))
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            self.cache_hits += 1
            return hit
        self.cache_misses += 1
        d = optimise(soil, load, v_kmh, None, self.model)
        hit = (d.optimal_pressure_kpa, d.binding_constraint)
        if self.config.cache_size:
            self._cache[key] = hit
            if len(self._cache) > self.config.cache_size:
                self._cache.popitem(last=False)
        return hit

    def resistance_n(self, soils, loads, wheels, pressure_kpa):
        """Sum of the wheels' R (N) at one pressure, and the largest sinkage (m)."""
        r, z = self.resistances(soils, loads, wheels, [pressure_kpa])
        return float(r[0]), float(z[0])

    def resistances(self, soils, loads, wheels, pressures_kpa):
        """Sums of the wheels' R (N) and their largest sinkage (m) at each pressure (two
        arrays); wheels on one soil under one load are computed once."""
        groups = {}
        for w in wheels:
            key = (soil_key(soils[w]), loads[w])
            groups.setdefault(key, [w, 0])[1] += 1
        total = sink = 0.0
        for first, count in groups.values():
            c = self.model.curve(soils[first], loads[first], pressures_kpa)
            total = total + count * c['total_resistance_N']
            sink = np.maximum(sink, c['sinkage_m'])
        return total, sink

    def optimum(self, soils, loads, wheels, v_kmh, lo, hi):
        """(pressure kPa, binding) minimising the channel's summed resistance on [lo, hi].

        Wheels on one soil with one load (the usual axle): the single-wheel optimum
        (``core.mobility.optimise``), clamped. Otherwise a grid of the summed R(p)
        refined by bounded Brent."""
        first = wheels[0]
        uniform = all(soils[w] is soils[first] or soil_key(soils[w]) == soil_key(soils[first])
                      for w in wheels) and all(loads[w] == loads[first] for w in wheels)
        if uniform:
            p, binding = self._single(soils[first], loads[first], v_kmh)
            if p <= lo:
                return lo, binding if abs(p - lo) < 1e-6 else 'channel_min'
            if p >= hi:
                return hi, binding if abs(p - hi) < 1e-6 else 'channel_max'
            return p, binding
        if hi - lo <= self.model.xatol_kpa:
            return lo, 'channel_min'
        grid = np.linspace(lo, hi, self.model.grid_points)
        total = self.resistances(soils, loads, wheels, grid)[0]
        i = int(np.argmin(total))

        def f(p):
            return self.resistance_n(soils, loads, wheels, p)[0]
        res = minimize_scalar(f, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]),
                              method='bounded', options={'xatol': self.model.xatol_kpa})
        best, best_r = float(res.x), float(res.fun)
        for end in (lo, hi):
            if f(end) <= best_r:
                best, best_r = end, f(end)
        tol = 10.0 * self.model.xatol_kpa
        if abs(best - lo) <= tol:
            return lo, 'channel_min'
        if abs(best - hi) <= tol:
            return hi, 'channel_max'
        return best, 'none'

    def rate_kpa_per_s(self, wheels, rise):
        """The CTIS's rate for a channel: venting at the deflation rate, inflating at the
        compressor's flow shared by the channel's wheels."""
        if not rise:
            return self.compressor.deflation_rate_kpa_per_s
        return self.compressor.inflation_rate_kpa_per_s(self.vehicle.tyre_air_volume_m3,
                                                        len(wheels))

    def max_safe_speed_kmh(self, wheels, pressures, loads):
        """The channel's advisory: the lowest of its wheels' at their measured pressures."""
        table = self.model.limits.speed_table
        tol = self.config.advisory_tolerance_kpa
        return min(table.max_safe_speed_kmh(pressures[w] + tol, max(loads[w], 1.0))[0]
                   for w in wheels)

    # -- the decision ---------------------------------------------------------------------
    def decide(self, speed_mps, pressures, soils, loads=None, distance_m=None,
               soil_map: SoilMap = None, reserve_kpa=None, holds=None):
        """One decision; returns a :class:`VehicleDecision`.

        ``speed_mps``: vehicle speed; ``pressures``: wheel -> measured pressure (kPa);
        ``soils``: wheel -> its soil estimate (a Soil, or None before one exists);
        ``loads``: wheel -> load (N; default the static loads); ``distance_m``: the front
        axle's route distance and ``soil_map`` the front's estimates (both needed for
        preview and the budget's look-ahead); ``reserve_kpa``: the air reserve (None:
        unknown, taken as above the threshold); ``holds``: wheel -> the pressure (kPa) a
        channel with no soil estimate for that wheel holds instead of its measured one
        (a dropped estimate; the mean over the channel's wheels that have one).
        ParameterError for a missing wheel, a bad value, or limits that leave a channel no
        admissible pressure.
        """
        t0 = time.perf_counter()
        cfg = self.config
        wheels_all = self.vehicle.wheels
        loads = self.vehicle.wheel_loads() if loads is None else loads
        for name, table in (('pressures', pressures), ('soils', soils), ('loads', loads)):
            missing = [w for w in wheels_all if w not in table]
            if missing:
                raise ParameterError(f'VehiclePlanner.decide: {name} has no wheel '
                                     f'{missing[0]!r}')
        for w in wheels_all:
            check('VehiclePlanner.decide', f'pressures[{w!r}]', pressures[w], 0.0, 2000.0,
                  low_open=True)
            check('VehiclePlanner.decide', f'loads[{w!r}]', loads[w], 0.0, 1e7,
                  low_open=True)
        v_kmh = self.decision_speed_kmh(speed_mps)
        braking_hold = (reserve_kpa is not None
                        and reserve_kpa < self.compressor.reserve_threshold_kpa)
        plans = {}
        holds = holds or {}
        for w, kpa in holds.items():
            check('VehiclePlanner.decide', f'holds[{w!r}]', kpa, 0.0, 2000.0, low_open=True)
        for group, wheels in self.groups.items():
            held = [holds[w] for w in wheels if w in holds]
            plans[group] = self._plan(group, wheels, pressures, soils, loads, v_kmh,
                                      speed_mps, distance_m, soil_map,
                                      sum(held) / len(held) if held else None)
        safety_pending = any(p['safety'] for p in plans.values())
        out, setpoints = {}, {}
        notes = []
        total_now = total_set = 0.0
        for group, plan in plans.items():
            wheels = self.groups[group]
            target, binding = plan['target'], plan['binding']
            p_now = plan['measured']
            rise = target > p_now + cfg.deadband_kpa
            if cfg.compressor_budget and rise and not plan['safety']:
                hold = max(min(p_now, plan['hi']), plan['lo'])
                if safety_pending:
                    target, binding = hold, 'safety_first'
                elif self._wasted_rise(plan, wheels, p_now, target, soils, loads, v_kmh,
                                       speed_mps, distance_m, soil_map):
                    target, binding = hold, 'compressor_budget'
            rise = target > p_now + cfg.deadband_kpa
            for w in wheels:
                setpoints[w] = target
            r_now = r_set = sink = math.nan
            if plan['estimated']:
                r, z = self.resistances(soils, loads, wheels, [p_now, target])
                r_now, r_set, sink = float(r[0]), float(r[1]), float(z[1])
                total_now += r_now
                total_set += r_set
            else:
                total_now = total_set = math.nan
            out[group] = GroupDecision(
                group=group, wheels=tuple(wheels), setpoint_kpa=float(target),
                measured_kpa=float(p_now), optimum_kpa=float(plan['optimum']),
                lower_kpa=float(plan['lo']), upper_kpa=float(plan['hi']),
                lower_constraint=plan['lo_name'], binding=binding,
                resistance_current_n=float(r_now), resistance_setpoint_n=float(r_set),
                sinkage_setpoint_m=float(sink),
                max_safe_speed_kmh=float(self.max_safe_speed_kmh(wheels, pressures, loads)),
                preview=plan['preview'], preview_soil=plan['preview_soil'],
                preview_distance_m=plan['preview_distance_m'],
                time_to_change_s=plan['time_to_change_s'], lead_time_s=plan['lead_time_s'],
                safety_inflation=plan['safety'], brake_priority=bool(rise and braking_hold))
            if rise and braking_hold:
                notes.append(f'{group}: inflation waits for the air reserve '
                             f'({reserve_kpa:.0f} < '
                             f'{self.compressor.reserve_threshold_kpa:.0f} kPa)')
        limiting = min(out, key=lambda g: out[g].max_safe_speed_kmh)
        return VehicleDecision(
            groups=out, setpoints_kpa=setpoints,
            max_safe_speed_kmh=out[limiting].max_safe_speed_kmh, limiting_group=limiting,
            resistance_current_n=float(total_now), resistance_setpoint_n=float(total_set),
            decision_speed_kmh=float(v_kmh), decision_s=time.perf_counter() - t0,
            notes=tuple(notes))

    def _plan(self, group, wheels, pressures, soils, loads, v_kmh, speed_mps, distance_m,
              soil_map, held=None):
        """The target of one channel before the budget (a dict); ``held``: what it holds
        without an estimate (None: its measured pressure)."""
        cfg = self.config
        lo, lo_name, hi, _ = self.interval(wheels, loads, v_kmh)
        p_now = sum(pressures[w] for w in wheels) / len(wheels)
        estimated = all(soils[w] is not None for w in wheels)
        plan = {'group': group, 'lo': lo, 'hi': hi, 'lo_name': lo_name, 'measured': p_now,
                'estimated': estimated, 'preview': False, 'preview_soil': '',
                'preview_distance_m': math.nan, 'time_to_change_s': math.nan,
                'lead_time_s': math.nan,
                'safety': lo > p_now + cfg.deadband_kpa}
        if not estimated:
            base = p_now if held is None else held
            target = min(max(base, lo), hi)
            plan.update(target=target, optimum=math.nan,
                        binding=(lo_name if target > base else
                                 'no_estimate' if held is None else 'held'))
            return plan
        target, binding = self.optimum(soils, loads, wheels, v_kmh, lo, hi)
        plan.update(target=target, optimum=target, binding=binding)
        ahead = self._ahead(group, distance_m, soil_map, speed_mps)
        if ahead is not None:
            d_change, soil_next, time_to = ahead
            nxt = {w: soil_next for w in wheels}
            p_next, b_next = self.optimum(nxt, loads, wheels, v_kmh, lo, hi)
            rise = p_next > p_now
            lead = (abs(p_next - p_now) / self.rate_kpa_per_s(wheels, rise)
                    + cfg.preview_margin_s)
            plan.update(preview_soil=soil_next.name, preview_distance_m=d_change,
                        time_to_change_s=time_to, lead_time_s=lead)
            if time_to <= lead and abs(p_next - target) > cfg.deadband_kpa:
                plan.update(target=p_next, binding=b_next, preview=True)
        return plan

    def _ahead(self, group, distance_m, soil_map, speed_mps):
        """(distance, soil, time to reach s) of the next change the map holds ahead of a
        channel, or None (preview off, no map, no distance, standing still, nothing
        ahead)."""
        if (not self.config.preview or soil_map is None or distance_m is None
                or speed_mps <= 0.0):
            return None
        position = distance_m - self.offsets[group]
        nxt = soil_map.next_change(position)
        if nxt is None:
            return None
        return nxt[0], nxt[1], (nxt[0] - position) / speed_mps

    def _wasted_rise(self, plan, wheels, p_now, target, soils, loads, v_kmh, speed_mps,
                     distance_m, soil_map):
        """True when a resistance-saving rise cannot be finished before the channel reaches
        a soil whose optimum is lower (budget rule (b))."""
        ahead = self._ahead(plan['group'], distance_m, soil_map, speed_mps)
        if ahead is None:
            return False
        _, soil_next, time_to = ahead
        nxt = {w: soil_next for w in wheels}
        p_next, _ = self.optimum(nxt, loads, wheels, v_kmh, plan['lo'], plan['hi'])
        if p_next >= target - self.config.deadband_kpa:
            return False
        needed = (target - p_now) / self.rate_kpa_per_s(wheels, True)
        return needed > time_to
