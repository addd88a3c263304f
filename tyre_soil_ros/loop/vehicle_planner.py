"""The vehicle planner's loop, ROS-free: every wheel's inputs in, one vehicle decision out.

:class:`VehiclePlannerLoop` keeps the latest value of every input the vehicle node receives
(per wheel: the measured tyre pressure and load, and the soil's Bekker k and n estimates;
for the vehicle: its speed, the first axle's route distance and the air reserve) and on
:meth:`VehiclePlannerLoop.decide` calls :class:`~tyre_soil_ros.core.vehicle_planner.
VehiclePlanner` (doc/vehicle.md: per-channel optimum within every wheel's limits, preview,
compressor budget, speed advisory). The first axle's soil estimates are recorded by route
distance in a :class:`~tyre_soil_ros.core.vehicle_planner.SoilMap` as they arrive, so the
rear channels can preview them; and a rear wheel that has passed a change the map holds
before its own estimator has identified the new soil is decided on the map's soil there
(:meth:`VehiclePlannerLoop.soil_for_decision`). Stamps are integer ns of the node clock;
nothing here reads a clock.

Inputs that are missing or stale: no decision is published until every wheel's pressure
has been measured (a setpoint needs a pressure to start from, as the single-wheel planner);
a wheel without a soil estimate holds its channel's pressure (the core's ``no_estimate``);
a stale or missing speed is taken as the speed table's fastest setting (the highest
p_min: the conservative answer); a missing distance switches preview off for that
decision. A decision that fails (no admissible pressure) holds the last setpoints and is
counted.

Parameters: the safety limits are the single-wheel planner's parameters
(``schemas/vehicle_planner.py``) under its rule (:class:`~tyre_soil_ros.loop.limit_guard.
LimitGuard`, shared with :class:`~tyre_soil_ros.loop.planner.PlannerLoop`):
:meth:`VehiclePlannerLoop.check_parameters` is the node's validator; a change that loosens
a limit is refused unless the vehicle stands still (a fresh ``vehicle/speed`` below
``standstill_speed_mps``), naming the parameter with its old and new value; accepted limit
changes are logged with old and new values and the last of each kind is on /diagnostics.
"""

import math
from typing import NamedTuple

from ..core.errors import ParameterError
from ..core.mobility import bekker_soil, compare_limits
from ..core.profiles import get_profile, load_library
from ..core.vehicle_planner import PlannerConfig, SoilMap, VehiclePlanner
from ..schemas.vehicle_planner import build_vehicle_model
from .limit_guard import LimitGuard
from .planner import guarded_changes

NS = 1_000_000_000
#: The soil whose strength (c, phi) the Bekker estimates are wrapped in (unused by the
#: decision, which needs only k and n; the single-wheel planner's default).
STRENGTH_PROFILE = 'paper_loose_sand'
#: Rejection reasons counted on /diagnostics.
REASONS = ('not_finite', 'negative', 'out_of_range', 'stale', 'invalid', 'decision_failed',
           'loosen_while_moving')


class Decision(NamedTuple):
    """What one decision publishes: stamp (ns), wheel -> setpoint (kPa), the vehicle's
    speed advisory (m/s), the core's VehicleDecision."""

    stamp_ns: int
    setpoints_kpa: dict
    advisory_mps: float
    decision: object


def planner_config(values):
    """core.vehicle_planner.PlannerConfig of the parameter values."""
    return PlannerConfig(speed_margin_kmh=values['speed_margin_kmh'],
                         advisory_tolerance_kpa=values['advisory_tolerance_kpa'],
                         preview=values['preview'],
                         preview_margin_s=values['preview_margin_s'],
                         compressor_budget=values['compressor_budget'],
                         deadband_kpa=values['deadband_kpa'])


class VehiclePlannerLoop(LimitGuard):
    """The vehicle planner without ROS (module docstring)."""

    def __init__(self, vehicle, values):
        self.vehicle = vehicle
        self.values = dict(values)
        self.model = build_vehicle_model(self.values, vehicle)
        self.planner = VehiclePlanner(vehicle, model=self.model,
                                      config=planner_config(self.values))
        self._init_limit_log()
        self.template = get_profile(STRENGTH_PROFILE, load_library())
        self.front = tuple(vehicle.axles[0].wheels)
        self.soil_map = SoilMap()
        wheels = vehicle.wheels
        self.pressure = {w: None for w in wheels}        # (kPa, stamp)
        self.load = {w: None for w in wheels}            # (N, stamp)
        self.bekker = {w: {'k': None, 'n': None} for w in wheels}
        #: wheel -> True while its estimate is dropped (a k flagged invalid after a valid one).
        self.dropped = {w: False for w in wheels}
        #: wheel -> its route position (m) when its current k, n pair was completed.
        self.estimated_at = {w: None for w in wheels}
        self.offsets = {w: vehicle.offset_m(w) for w in wheels}
        self.speed = self.distance = self.reserve = None  # (value, stamp)
        self.rejections = {r: 0 for r in REASONS}
        self.last_rejection = ''
        self.decisions = 0
        self.preview_decisions = 0
        self.last = None
        self.decision_s = []

    # -- parameters -----------------------------------------------------------------------
    @property
    def speed_mps(self):
        """The last valid vehicle speed (m/s), None before any."""
        return None if self.speed is None else self.speed[0]

    def speed_stale(self, now_ns):
        """True when no valid vehicle speed arrived within ``speed_timeout_s``."""
        return not self._fresh(self.speed, now_ns)

    def validate_candidate(self, candidate):
        """None, or the reason the values cannot build the vehicle's model and settings."""
        try:
            build_vehicle_model(candidate, self.vehicle)
            planner_config(candidate)
        except ParameterError as exc:
            return str(exc)
        return None

    def limit_changes(self, candidate):
        """LimitChange list from the current values to ``candidate`` (all values)."""
        new_model = build_vehicle_model(candidate, self.vehicle)
        return (compare_limits(self.model.limits, new_model.limits)
                + guarded_changes(self.values, candidate))

    def _reject(self, reason, text):
        self.rejected('parameters', reason, text)

    def configure(self, values):
        """Apply accepted parameter changes (any subset of the values); returns the events
        of the limit changes (old and new values, :meth:`log_limit_changes`)."""
        candidate = dict(self.values, **values)
        changes = self.limit_changes(candidate)
        self.values = candidate
        self.model = build_vehicle_model(self.values, self.vehicle)
        self.planner = VehiclePlanner(self.vehicle, model=self.model,
                                      config=planner_config(self.values))
        return self.log_limit_changes(changes)

    # -- inputs ---------------------------------------------------------------------------
    def rejected(self, source, reason, text=''):
        """Count a rejected input."""
        key = reason if reason in self.rejections else 'invalid'
        self.rejections[key] += 1
        self.last_rejection = f'{source}: {text or reason}'

    def on_pressure(self, wheel, kpa, stamp_ns):
        """sensors/tyre_pressure of a wheel (kPa)."""
        if not kpa > 0.0:
            return self.rejected(f'{wheel} pressure', 'out_of_range', f'{kpa} kPa <= 0')
        self.pressure[wheel] = (kpa, stamp_ns)

    def on_load(self, wheel, newton, stamp_ns):
        """sensors/load of a wheel (N)."""
        if not newton > 0.0:
            return self.rejected(f'{wheel} load', 'out_of_range', f'{newton} N <= 0')
        self.load[wheel] = (newton, stamp_ns)

    def on_bekker(self, wheel, key, value, valid, stamp_ns):
        """estimate/bekker_k or bekker_n of a wheel (``stamp_ns``: the message's stamp, the
        estimate's sample); a front wheel's soil is recorded in the map at the first axle's
        distance."""
        if key == 'k' and not valid:
            # Its producer restarted the fit on a new soil: the k held describes the soil
            # the wheel has left. Dropped; the wheel's channel holds its last setpoint.
            self.dropped[wheel] = self.dropped[wheel] or self.bekker[wheel]['k'] is not None
            self.bekker[wheel]['k'] = None
            return self.rejected(f'{wheel} bekker_k', 'invalid', f'k = {value} flagged '
                                 'invalid (a new fit): soil estimate dropped')
        if key == 'k' and not value > 0.0:
            return self.rejected(f'{wheel} bekker_k', 'invalid', f'k = {value} <= 0')
        if key == 'n' and not 0.0 < value <= 3.0:
            return self.rejected(f'{wheel} bekker_n', 'out_of_range', f'n = {value}')
        b = self.bekker[wheel]
        b[key] = (value, stamp_ns)
        if key == 'k':
            self.dropped[wheel] = False
        # The estimator publishes k and n of one sample with the same stamp: record the pair
        # once it is complete (a new k with the previous n is no soil anyone estimated).
        complete = b['k'] is not None and b['n'] is not None and b['k'][1] == b['n'][1]
        if complete and self.distance is not None:
            self.estimated_at[wheel] = self.distance[0] - self.offsets[wheel]
            if wheel in self.front:
                self.soil_map.record(self.distance[0], self.soil(wheel))

    def on_speed(self, mps, stamp_ns):
        """vehicle/speed (m/s)."""
        if not mps >= 0.0:
            return self.rejected('speed', 'negative', f'{mps} m/s')
        self.speed = (mps, stamp_ns)

    def on_distance(self, metres, stamp_ns):
        """vehicle/distance: the first axle's route distance (m)."""
        self.distance = (metres, stamp_ns)

    def on_reserve(self, kpa, stamp_ns):
        """vehicle/compressor/reserve (kPa)."""
        if not kpa >= 0.0:
            return self.rejected('reserve', 'negative', f'{kpa} kPa')
        self.reserve = (kpa, stamp_ns)

    def soil(self, wheel):
        """The wheel's soil estimate as a Soil (None until both k and n have arrived)."""
        b = self.bekker[wheel]
        if b['k'] is None or b['n'] is None:
            return None
        return bekker_soil(b['k'][0], b['n'][0], self.template)

    def soil_for_decision(self, wheel):
        """The soil a wheel is decided on: its own estimate, unless the preview map holds a
        soil change between where that estimate was made and where the wheel is now. Then
        its estimate is of the soil behind it, and the map's soil at its position (what the
        first axle estimated there) is used until the wheel's own estimate of the new soil
        arrives (with preview only)."""
        own = self.soil(wheel)
        since = self.estimated_at[wheel]
        if (not self.values['preview'] or wheel in self.front or self.distance is None
                or since is None):
            return own
        here = self.distance[0] - self.offsets[wheel]
        change = self.soil_map.next_change(since)
        if change is None or change[0] > here:
            return own
        # Beyond what the map covers (the first axle's last estimate was made behind this
        # wheel's position): its last soil.
        return self.soil_map.soil_at(min(here, self.soil_map.covered_m)) or own

    def holds(self):
        """wheel -> the setpoint (kPa) its channel holds while its estimate is dropped: the
        last decided one (none before a first decision: the measured pressure)."""
        if self.last is None:
            return {}
        return {w: self.last.setpoints_kpa[w] for w, gone in self.dropped.items() if gone}

    # -- the decision ---------------------------------------------------------------------
    def _fresh(self, item, now_ns):
        return item is not None and now_ns - item[1] <= self.values['speed_timeout_s'] * NS

    def decide(self, now_ns):
        """One decision, or None while a wheel's pressure is unknown."""
        if any(p is None for p in self.pressure.values()):
            return None
        speed = self.speed[0] if self._fresh(self.speed, now_ns) else math.inf
        if not math.isfinite(speed):
            speed = 1e3            # the core caps the decision speed at the table's fastest
        loads = {w: (self.load[w][0] if self.load[w] is not None else None)
                 for w in self.vehicle.wheels}
        if any(v is None for v in loads.values()):
            loads = None                       # the static loads until every wheel reports
        distance = self.distance[0] if self.distance is not None else None
        reserve = self.reserve[0] if self.reserve is not None else None
        try:
            decision = self.planner.decide(
                speed, {w: p[0] for w, p in self.pressure.items()},
                {w: self.soil_for_decision(w) for w in self.vehicle.wheels}, loads, distance,
                self.soil_map, reserve, self.holds())
        except ParameterError as exc:
            self.rejected('decision', 'decision_failed', str(exc))
            if self.last is None:
                return None
            return self.last._replace(stamp_ns=now_ns)
        self.decisions += 1
        self.preview_decisions += any(g.preview for g in decision.groups.values())
        self.decision_s.append(decision.decision_s)
        del self.decision_s[:-1000]
        self.last = Decision(now_ns, dict(decision.setpoints_kpa),
                             decision.max_safe_speed_kmh / 3.6, decision)
        return self.last

    def status(self, now_ns=None):
        """(level, message, values) of /diagnostics (``now_ns``: to report standstill)."""
        values = {'vehicle': self.vehicle.name, 'decisions': self.decisions,
                  'preview_decisions': self.preview_decisions,
                  'soil_map_entries': len(self.soil_map),
                  'preview': self.values['preview'],
                  'limit_tightenings': self.tightenings, 'limit_loosenings': self.loosenings,
                  'last_limit_tightening': self.last_tightening,
                  'last_limit_loosening': self.last_loosening}
        if now_ns is not None:
            values['standstill'] = self.standstill(now_ns)
        for reason, count in self.rejections.items():
            values[f'rejected_{reason}'] = count
        values['last_rejection'] = self.last_rejection
        missing = [w for w, p in self.pressure.items() if p is None]
        problems = []
        if missing:
            problems.append('no tyre pressure yet from ' + ', '.join(missing))
        dropped = [w for w, gone in self.dropped.items() if gone]
        if dropped:
            problems.append('soil estimate dropped (a k flagged invalid: a new fit) for '
                            + ', '.join(dropped) + ': holding the setpoint')
        if self.decision_s:
            ordered = sorted(self.decision_s)
            values['decision_ms_median'] = 1e3 * ordered[len(ordered) // 2]
            values['decision_ms_max'] = 1e3 * ordered[-1]
        if self.last is not None:
            d = self.last.decision
            values['max_safe_speed_kmh'] = d.max_safe_speed_kmh
            values['limiting_group'] = d.limiting_group
            values['resistance_current_n'] = d.resistance_current_n
            values['resistance_setpoint_n'] = d.resistance_setpoint_n
            for name, g in d.groups.items():
                values[f'{name}_setpoint_kpa'] = g.setpoint_kpa
                values[f'{name}_binding'] = g.binding
                values[f'{name}_preview'] = g.preview
                values[f'{name}_lower_kpa'] = g.lower_kpa
            problems += list(d.notes)
        return ('warn' if problems else 'ok'), ('; '.join(problems) or 'deciding'), values
