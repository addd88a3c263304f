"""The vehicle simulator's loop, ROS-free: the wheels' plants on one route, one air supply.

:class:`VehicleSimulatorLoop` drives one :class:`~tyre_soil_ros.loop.simulator.SimulatorLoop`
per wheel (the single-wheel simulator's loop, unchanged: its plant, sensors, noise, truth and
command channel) through a :class:`~tyre_soil_ros.core.route.Route` with a
:class:`~tyre_soil_ros.core.vehicle.Vehicle` (doc/vehicle.md). Before every batch of plant
steps (:meth:`VehicleSimulatorLoop.prepare`) it sets, for every wheel, at the route time of
the batch's start:

* the soil under the wheel: ``route.soil_under(vehicle.offset_m(wheel), t)``, so each wheel
  meets a soil change offset / v after the first axle (returned as changes for the caller
  to apply: the node goes through the wheel's ``soil_profile`` parameter);
* the wheel load: ``vehicle.wheel_loads(route.acceleration_at(t))``, the static axle load
  plus the longitudinal load transfer, held over the batch;
* the speed: ``route.speed_at(t)`` (``sensors/speed`` of every wheel, and its patch lag);
* the tyre pressure: the wheel's CTIS valve asks for the rate of its first-order lag
  towards the commanded setpoint (``core.compressor.demand_kpa_per_s``), the shared
  :class:`~tyre_soil_ros.core.compressor.Compressor` grants what its flow, the sharing
  between the wheels inflating at once and the brake priority allow, and the pressure moves
  by that rate (``core.compressor.step_pressure``). The wheels' loops run with actuation
  ``none``: their own CTIS (a fixed 10 kPa/s) is not used; the pressure channel of each still
  validates and times out the wheel's ``command/tyre_pressure`` (its watchdog: a timed-out
  setpoint holds the pressure).

The brakes take ``brake_air_lps`` of free air from the reserve while the route decelerates
[assumption, as the offline drive of core/vehicle_planner.py]. The batch (20 ms at the
vehicle's default update period) holds load, speed and pressure: the CTIS moves below
1 kPa/s, so a batch changes the pressure by less than 0.02 kPa. Nothing here reads a clock.
"""

import math
from typing import NamedTuple

from ..core.compressor import Compressor, demand_kpa_per_s, step_pressure

NS = 1_000_000_000


class ConstantInput:
    """A load or speed held over a batch, in the form the wheel's loop calls its scenarios
    (a scalar or an array of times in, the same shape out)."""

    __slots__ = ('value',)

    def __init__(self, value):
        self.value = float(value)

    def __call__(self, t):
        import numpy as np
        t = np.asarray(t, dtype=float)
        return np.full(t.shape, self.value) if t.ndim else self.value


class WallLock:
    """Steps to do for the simulation to keep up with a steady wall clock at a real-time
    factor, as the single-wheel loop locks itself (``SimulatorLoop.steps_due``): a late tick
    catches up on the next one, at most four periods' worth per tick (beyond that the lag is
    dropped and counted in ``overruns``); a (re)start after a pause or a change of the
    factor anchors the lock."""

    def __init__(self, dt_s, period_s):
        self.dt, self.period_s = float(dt_s), float(period_s)
        self.overruns = 0
        self._anchor = None          # (wall time, steps, real-time factor)

    def steps_due(self, wall_s, steps, real_time_factor, paused=False):
        """Steps to do now, ``steps`` having been done."""
        if paused:
            self._anchor = None
            return 0
        if self._anchor is None or self._anchor[2] != real_time_factor:
            self._anchor = (wall_s, steps, real_time_factor)
            return 0
        wall0, steps0, rtf = self._anchor
        n = steps0 + int(round((wall_s - wall0) * rtf / self.dt)) - steps
        limit = max(1, int(math.ceil(4.0 * self.period_s * rtf / self.dt)))
        if n > limit:
            self.overruns += 1
            n = limit
            self._anchor = (wall_s, steps + n, rtf)
        return max(n, 0)


class VehicleState(NamedTuple):
    """The vehicle at a batch's start: route time (s), first-axle distance (m), speed (m/s),
    acceleration (m/s^2), wheel -> soil, wheel -> load (N), wheel -> pressure (kPa),
    wheel -> setpoint (kPa, None: no command), wheel -> granted CTIS rate (kPa/s), the
    reserve (kPa), and whether brake priority holds the inflation."""

    route_time_s: float
    distance_m: float
    speed_mps: float
    acceleration_mps2: float
    soils: dict
    loads_n: dict
    pressures_kpa: dict
    setpoints_kpa: dict
    rates_kpa_per_s: dict
    reserve_kpa: float
    brake_priority: bool


class VehicleSimulatorLoop:
    """The vehicle's wheels on the route (module docstring).

    ``wheels``: wheel name -> its SimulatorLoop (the same internal step, actuation none),
    in the vehicle's order. ``start_s``: the route time of simulated time 0 (a run may start
    part-way along the route). The wheels start at the static state of their load on the
    soil under them.
    """

    def __init__(self, vehicle, route, wheels, start_s=0.0):
        missing = [w for w in vehicle.wheels if w not in wheels]
        if missing:
            raise ValueError(f'vehicle {vehicle.name!r}: no simulator for wheel '
                             f'{missing[0]!r}')
        self.vehicle, self.route = vehicle, route
        self.wheels = {w: wheels[w] for w in vehicle.wheels}
        first = next(iter(self.wheels.values()))
        self.dt = first.dt
        if any(abs(w.dt - self.dt) > 1e-15 for w in self.wheels.values()):
            raise ValueError('every wheel\'s simulator needs the same internal_step_s')
        self.start_s = float(start_s)
        self.offsets = {w: vehicle.offset_m(w) for w in self.wheels}
        self.compressor = Compressor(vehicle.compressor, vehicle.tyre_volumes())
        self.ctis = {w: loop.plant.config.ctis for w, loop in self.wheels.items()}
        self.steps = 0
        self.soil_changes = 0
        self.state = None
        t = self.start_s
        loads = vehicle.wheel_loads(route.acceleration_at(t))
        for wheel, loop in self.wheels.items():
            loop.load = ConstantInput(loads[wheel])
            loop.speed = ConstantInput(route.speed_at(t))
        self._inflating = {w: 0.0 for w in self.wheels}

    # -- time -----------------------------------------------------------------------------
    @property
    def sim_time_s(self):
        """Simulated time since the start, s."""
        return self.steps * self.dt

    @property
    def route_time_s(self):
        """The route's time now: start_s + simulated time."""
        return self.start_s + self.sim_time_s

    def soils_now(self):
        """wheel -> the soil under it at the current route time."""
        return self._soils(self.route_time_s)

    def _soils(self, t):
        """wheel -> the soil under it at route time t."""
        return {w: self.route.soil_under(self.offsets[w], t) for w in self.wheels}

    def settle(self):
        """Put every wheel at the static state of its load on its soil, at its pressure
        (call after the soils of :meth:`soils_now` are applied)."""
        for loop in self.wheels.values():
            plant = loop.plant
            load = float(loop.load(0.0))
            plant.patch_deflection_m = plant.static_patch_deflection(load)
            plant.x = plant.static_state(load)

    # -- a batch --------------------------------------------------------------------------
    def prepare(self, n, now_ns):
        """Set loads, speed and pressures for the next ``n`` steps; return
        (soil changes {wheel: profile}, :class:`VehicleState`). ``now_ns``: the wheels'
        command clock (their node's time), for the commands' watchdog."""
        route, vehicle = self.route, self.vehicle
        t = self.route_time_s
        speed, accel = route.speed_at(t), route.acceleration_at(t)
        loads = vehicle.wheel_loads(accel)
        soils = self._soils(t)
        changes = {w: s for w, s in soils.items()
                   if s != self.wheels[w].plant.config.soil.name}
        self.soil_changes += len(changes)
        span = max(n, 1) * self.dt
        setpoints, demands, pressures = {}, {}, {}
        for wheel, loop in self.wheels.items():
            loop.load = ConstantInput(loads[wheel])
            loop.speed = ConstantInput(speed)
            pa = loop.channels['pressure'].current(now_ns)
            setpoints[wheel] = None if pa is None else pa * 1e-3
            pressures[wheel] = loop.plant.pressure_kpa
            demands[wheel] = 0.0 if setpoints[wheel] is None else demand_kpa_per_s(
                pressures[wheel], setpoints[wheel], span, self.ctis[wheel])
        use = (vehicle.compressor.brake_air_lps * 1e-3) if accel < 0.0 else 0.0
        step = self.compressor.step(span, demands, use)
        for wheel, loop in self.wheels.items():
            if setpoints[wheel] is not None:
                loop.plant.pressure_kpa = step_pressure(
                    pressures[wheel], setpoints[wheel], span, self.ctis[wheel],
                    step.rates_kpa_per_s[wheel])
        self.state = VehicleState(t, route.distance_at(t), speed, accel, soils, loads,
                                  {w: loop.plant.pressure_kpa for w, loop in self.wheels.items()},
                                  setpoints, dict(step.rates_kpa_per_s), step.reserve_kpa,
                                  step.brake_priority)
        return changes, self.state

    def advanced(self, n):
        """Note that every wheel's loop has advanced ``n`` steps."""
        self.steps += int(n)

    def run_batch(self, n, now_ns=0):
        """:meth:`prepare`, apply the soil changes through each wheel's loop (its
        ``request``), advance every wheel; return {wheel: samples} (for a loop without a
        node: the tests and the offline drive)."""
        changes, _ = self.prepare(n, now_ns)
        for wheel, soil in changes.items():
            reason = self.wheels[wheel].request({'soil_profile': soil})
            if reason:
                raise ValueError(f'wheel {wheel}: soil change to {soil!r} refused: {reason}')
        out = {w: loop.advance(n, now_ns) for w, loop in self.wheels.items()}
        self.advanced(n)
        return out

    # -- diagnostics ----------------------------------------------------------------------
    def status(self):
        """(level, message, values) of the vehicle's /diagnostics."""
        s = self.state
        values = {'route': self.route.name, 'vehicle': self.vehicle.name,
                  'sim_time_s': self.sim_time_s, 'route_time_s': self.route_time_s,
                  'soil_changes': self.soil_changes,
                  'reserve_kpa': float(self.compressor.reserve_kpa),
                  'brake_priority': bool(self.compressor.brake_priority)}
        problems = []
        if s is not None:
            values.update(distance_m=s.distance_m, speed_mps=s.speed_mps,
                          acceleration_mps2=s.acceleration_mps2)
            for w in self.wheels:
                values[f'{w}_soil'] = s.soils[w]
                values[f'{w}_load_n'] = float(s.loads_n[w])
                values[f'{w}_pressure_kpa'] = float(s.pressures_kpa[w])
                values[f'{w}_ctis_rate_kpa_per_s'] = float(s.rates_kpa_per_s[w])
                sp = s.setpoints_kpa[w]
                values[f'{w}_setpoint_kpa'] = math.nan if sp is None else float(sp)
            if s.brake_priority and any(
                    sp is not None and sp > s.pressures_kpa[w] + 0.5
                    for w, sp in s.setpoints_kpa.items()):
                problems.append(f'brake priority: reserve {s.reserve_kpa:.0f} kPa below '
                                f'{self.vehicle.compressor.reserve_threshold_kpa:g} kPa, '
                                'no inflation')
            if s.route_time_s > self.route.duration_s:
                problems.append('past the route\'s end')
        return ('warn' if problems else 'ok'), ('; '.join(problems) or 'running'), values
