"""The simulator's loop, ROS-free: plant, load, commands, clock lock, sensors, diagnostics.

:class:`SimulatorLoop` owns a :class:`~tyre_soil_ros.core.plant.Plant` and everything the
simulator node decides without ROS: it steps the plant at a fixed internal step, locks the
simulation to a wall (steady) clock it is given, validates and times out commands, decimates
and noises the sensor streams, applies the scripted terrain and the runtime parameter changes,
and computes the diagnostics values. Every call takes plain values (parameter dicts, stamps in
integer ns, wall times in s) and returns plain values: :meth:`SimulatorLoop.advance` returns
the :class:`Sample` of every stream due, in publication order, for the node to turn into
messages. Nothing here reads a clock.
"""

import csv
import math
from typing import Any, NamedTuple

import numpy as np

from ..core.commands import CommandChannel, REJECTION_REASONS
from ..core.errors import ParameterError, ProfileError
from ..core.noise import noise_streams
from ..core.plant import Plant
from ..core.rates import RateDivider
from ..core.terrain import TerrainSequence
from ..schemas.simulator import (build_load, build_plant_config, build_speed, COMMAND_KEYS,
                                 library_for, LOAD_KEYS, PLANT_KEYS, RATES, SPEED_KEYS)

NS = 1_000_000_000

#: Ticks over which the clock lock's phase is checked against the wheel samples' due times
#: (:meth:`SimulatorLoop.steps_due`); an assumption: 0.1 s at the default 5 ms timer, long
#: enough for the earliest tick of the window to be within a fraction of a step of the
#: timer's own schedule.
PHASE_WINDOW_TICKS = 20

#: A tick also does the step that falls due within this fraction of a step after its target
#: (:meth:`SimulatorLoop.steps_due`; the node publishes its samples when due, waiting at most
#: this long without a lead). An assumption: 0.1 of the 1 ms step covers a tick a few
#: microseconds early, and keeps the wait at a 1 ms timer (no lead) to 0.1 ms at most.
EARLY_STEPS = 0.1

#: Noise std parameters, in the order of :attr:`SimulatorLoop.noise_std`.
#: Columns of the plant-rate truth log (``truth_log_file``), SI units.
TRUTH_LOG_COLUMNS = ('time_s', 'wheel_m', 'soil_m', 'subsoil_m', 'wheel_mps', 'soil_mps',
                     'subsoil_mps', 'contact_force_n', 'in_contact', 'pressure_pa',
                     'actuator_force_n')
NOISE_KEYS = ('wheel_noise_m', 'wheel_velocity_noise_mps', 'deflection_noise_m',
              'deflection_velocity_noise_mps', 'load_noise_n', 'pressure_noise_pa',
              'actuator_force_noise_n')


class Sample(NamedTuple):
    """One publication: ``stream`` (wheel, deflection, load, actuator_force, pressure, truth,
    speed), its stamp in ns and its value.

    Values: wheel and deflection ``(position m, velocity m/s)``; load and actuator_force the
    force in N; pressure ``(pressure Pa, variance Pa^2)``; truth a :class:`Truth`; speed the
    vehicle's speed in m/s (over the step ending at the stamp).
    """

    stream: str
    stamp_ns: int
    value: Any


class Truth(NamedTuple):
    """Ground truth at a sample: masses' positions (m), velocities (m/s) and element forces
    (N: the tyre's contact force on the soil, the soil and the sub-soil elements), sinkage Zs
    (m), deflection Zw - Zs (m), soil stiffness (N/m), tyre pressure (Pa), and the contact:
    the tyre's force on the soil (N, 0 airborne; the same as ``effort[0]``) and whether the
    tyre touches it."""

    position: list
    velocity: list
    effort: list
    sinkage_m: float
    deflection_m: float
    soil_stiffness_n_per_m: float
    pressure_pa: float
    contact_force_n: float
    in_contact: bool


def check_values(values, cache):
    """Cross-parameter check of a candidate parameter set: None or the reason it is invalid.

    ``cache`` is the soil-library cache of :func:`~tyre_soil_ros.schemas.simulator.library_for`.
    """
    try:
        library = library_for(values, cache)
        build_plant_config(values, library)
        build_load(values)
        build_speed(values)
        TerrainSequence(values['terrain_sequence'] or (), known=library)
        step_rate = 1.0 / values['internal_step_s']
        for key in RATES:
            if values[key] > step_rate * (1 + 1e-9):
                return (f'{key} = {values[key]:g} is above the internal step rate '
                        f'{step_rate:g} Hz (1 / internal_step_s)')
    except (ParameterError, ProfileError) as exc:
        return str(exc)
    return None


class SimulatorLoop:
    """The simulator without ROS, built from a full dict of parameter values (the schema's).

    ``wall_s`` is the wall time of the start (for the achieved rates of :meth:`status`).
    ``set_soil_profile(profile)`` applies a scripted terrain change and returns None or the
    reason it failed; the node passes one that goes through its ``soil_profile`` parameter,
    the default goes through :meth:`request`. Invalid values raise :class:`ParameterError`.
    """

    def __init__(self, values, wall_s=0.0, set_soil_profile=None):
        self._library_cache = {}
        reason = check_values(values, self._library_cache)
        if reason:
            raise ParameterError(f'invalid parameter: {reason}')
        v = self.values = dict(values)
        self.dt = float(v['internal_step_s'])
        self.dt_ns = int(round(self.dt * NS))
        self.period_s = float(v['update_period_s'])
        self.clock_mode = bool(v['publish_clock'])
        self.steps = 0
        self.overruns = 0
        self.ticks = 0
        self.terrain_changes = 0
        self.last_terrain_error = ''
        self.force_n = 0.0           # the actuator force applied over the last step
        self.truth_log_file = v['truth_log_file']
        self._truth_rows = [] if self.truth_log_file else None
        self.truth_log_rows = 0
        if self.truth_log_file:
            with open(self.truth_log_file, 'w', encoding='utf-8', newline='') as stream:
                csv.writer(stream).writerow(TRUTH_LOG_COLUMNS)
        self._anchor = None          # (wall time, steps) the simulation is locked to
        self._phase = (0, math.inf)  # (ticks, least phase in steps) of the phase window
        self.phase_shifts = 0        # times the lock was moved onto the timer's phase
        self.waited_s = 0.0          # wall time the node waited for samples to fall due
        self._age = (0, 0.0, 0.0)    # wheel samples' (count, sum, max) age at publication
        self._elements_key = self._elements = self._elements_config = None
        self._diag_mark = (wall_s, 0, 0)
        self._rates = (0.0, 0.0)
        self._set_soil_profile = set_soil_profile or (
            lambda profile: self.request({'soil_profile': profile}))
        library = library_for(v, self._library_cache)
        self.plant = Plant(build_plant_config(v, library))
        self.load = build_load(v)
        self.speed = build_speed(v)
        self.terrain = TerrainSequence(v['terrain_sequence'] or (), known=library)
        self._noise = noise_streams(v['noise_seed'])
        self.noise_std = tuple(v[key] for key in NOISE_KEYS)
        self.dividers = {stream: RateDivider(v[key], self.dt) for key, stream in RATES.items()}
        self.channels = {
            'force': CommandChannel('actuator force', -v['max_actuator_force_n'],
                                    v['max_actuator_force_n'], v['command_timeout_s'],
                                    v['command_future_tolerance_s']),
            'pressure': CommandChannel('pressure setpoint', v['ctis_min_kpa'] * 1e3,
                                       v['ctis_max_kpa'] * 1e3, v['command_timeout_s'],
                                       v['command_future_tolerance_s'])}
        self.actuation = v['actuation']

    # -- parameters -----------------------------------------------------------------------
    def validate(self, values):
        """Cross-parameter check of a candidate parameter set; None or a reason."""
        return check_values(values, self._library_cache)

    def request(self, changes):
        """Validate ``changes`` against the current values and apply them; None or a reason
        (what the node's parameter service does, for a loop without a node)."""
        reason = self.validate(dict(self.values, **changes))
        if reason is None:
            self.apply(changes)
        return reason

    def apply(self, changed):
        """Apply accepted parameter changes (validated as a whole before); return the lines
        to log (terrain and actuation changes)."""
        self.values.update(changed)
        v, log = self.values, []
        if any(key in changed for key in PLANT_KEYS):
            old = self.plant.config
            config = build_plant_config(v, library_for(v, self._library_cache))
            self.plant.set_config(config)         # a terrain change: the state is continuous
            if 'nominal_pressure_kpa' in changed and self.actuation != 'pressure':
                self.plant.pressure_kpa = config.ctis.clamp(v['nominal_pressure_kpa'])
            self.plant.pressure_kpa = config.ctis.clamp(self.plant.pressure_kpa)
            if old.soil.name != config.soil.name:
                self.terrain_changes += 1
                log.append(f'terrain change at t = {self.sim_time_s:.3f} s: '
                           f'{old.soil.name} -> {config.soil.name}')
        if any(key in changed for key in LOAD_KEYS):
            self.load = build_load(v)
        if any(key in changed for key in SPEED_KEYS):
            self.speed = build_speed(v)
        if 'terrain_sequence' in changed:
            self.terrain = TerrainSequence(v['terrain_sequence'] or (),
                                           known=library_for(v, self._library_cache))
            self.terrain.skip_until(self.sim_time_s)
        if any(key in changed for key in COMMAND_KEYS):
            self.channels['force'].configure(
                -v['max_actuator_force_n'], v['max_actuator_force_n'], v['command_timeout_s'],
                v['command_future_tolerance_s'])
            self.channels['pressure'].configure(
                v['ctis_min_kpa'] * 1e3, v['ctis_max_kpa'] * 1e3, v['command_timeout_s'],
                v['command_future_tolerance_s'])
        for key, stream in RATES.items():
            if key in changed:
                self.dividers[stream].set_rate(v[key])
        if 'actuation' in changed and changed['actuation'] != self.actuation:
            log.append(f'actuation {self.actuation} -> {changed["actuation"]}')
            self.actuation = changed['actuation']
        if 'real_time_factor' in changed or 'paused' in changed:
            self._anchor = None      # re-lock to the wall clock at the next tick
        self.noise_std = tuple(v[key] for key in NOISE_KEYS)
        return log

    # -- time -----------------------------------------------------------------------------
    @property
    def sim_time_ns(self):
        """Simulated time in ns (internal steps done times the step)."""
        return self.steps * self.dt_ns

    @property
    def sim_time_s(self):
        """Simulated time in s."""
        return self.steps * self.dt

    def steps_due(self, wall_s):
        """Internal steps to do now for the simulation to be where the wall clock says.

        The simulation is locked to the steady clock: after ``wall_s - start`` wall seconds
        it has done ``(wall_s - start) * real_time_factor / internal_step_s`` steps, so a
        late or missed timer tick is caught up on the next one (a fixed number of steps per
        tick would silently run slower than real time whenever the executor misses ticks).
        A tick does at most four periods' worth of steps; if the machine cannot keep up the
        lag is dropped (the simulation runs slower than requested) and counted in
        ``overruns``. The first tick (and the first after a pause or a change of
        ``real_time_factor``) anchors the lock and returns 0; paused, it is always 0.

        With a lead (:attr:`lead_s`) the plant is stepped that far past the wall clock: the
        samples of the steps done by a tick fall due up to the lead after it, and the node
        publishes each at its stamp. The lock keeps a wheel sample due half the lead after
        the earliest tick of a phase window (:meth:`_aligned`).
        """
        v = self.values
        if v['paused']:
            self._anchor = None
            return 0
        rtf = v['real_time_factor']
        self.ticks += 1
        lead = self.lead_s * rtf / self.dt
        if self._anchor is None:
            # The steps done are half the lead ahead of the wall clock from here on (the
            # phase lock keeps a wheel sample half the lead past the earliest tick).
            self._anchor = (wall_s, self.steps - lead / 2)
            self._phase = (0, math.inf)
            return 0
        wall0, steps0 = self._anchor
        target = self._aligned(steps0 + (wall_s - wall0) * rtf / self.dt + lead, rtf,
                               lead / 2)
        # A step due up to EARLY_STEPS after the target is done now (the node waits for its
        # samples): a tick a few microseconds early must not push the sample that falls due
        # at the end of this batch into the next one (5 ms older when published), and a
        # step further ahead is left to the next tick (no long waits on a 1 ms timer).
        n = int(math.floor(target + EARLY_STEPS)) - self.steps
        limit = max(1, int(math.ceil(4.0 * self.period_s * rtf / self.dt)))
        if n > limit:
            self.overruns += 1
            n = limit
            self._anchor = (wall_s, self.steps + n - lead / 2)
            self._phase = (0, math.inf)
        return max(n, 0)

    @property
    def lead_s(self):
        """The lead in effect (wall s): ``publish_lead_s`` on a phase-locked timer (the
        simulation then steps that far ahead of the wall clock; :meth:`steps_due`), at most
        half the timer period; 0 with ``publish_clock`` or a timer without a fixed phase."""
        v = self.values
        if self.clock_mode or self._common_steps(v['real_time_factor']) is None:
            return 0.0
        return min(float(v['publish_lead_s']), 0.5 * self.period_s)

    def _common_steps(self, rtf):
        """Steps of the common period of the timer and the wheel stream, or None when the
        timer has no fixed phase against the wheel samples (a period that is not a whole
        number of steps, or a common period of one step)."""
        q = self.period_s * rtf / self.dt
        if abs(q - round(q)) > 1e-6:
            return None
        common = math.gcd(max(1, int(round(q))), self.dividers['wheel'].period_steps)
        return None if common == 1 else common

    def _aligned(self, target, rtf, centre=0.0):
        """The lock's step target (``target``: where the plant is to be stepped to, the lead
        included), moved once per :data:`PHASE_WINDOW_TICKS` ticks onto the timer's phase,
        so that a tick computes the wheel sample that falls due ``centre`` steps before the
        window's earliest tick's target (half the lead: a tick up to that much early still
        computes it, one up to the other half late still publishes it on time), not one
        that falls due just after it (where it waits a whole timer period).

        The lock is anchored at the first tick, whose lateness is arbitrary (a just-started
        node's first tick is often late), while the timer keeps its own schedule: with a
        5 ms timer and 200 Hz sensors a first tick 4 ms late leaves every sample 4 ms old
        when published. The phase of a tick is how many steps (mod the common period of the
        timer and the wheel stream) its target less ``centre`` comes after a wheel sample's
        due step; timer ticks
        are never early, so the least phase of a window is the lock's offset from the
        timer's schedule. If it exceeds half a step the anchor moves that much later: the
        next stamps are later by that much (once; at most one common period), stamps stay
        increasing, and no step is taken twice. A timer period that is not a whole number
        of steps (some real-time factors) has no fixed phase and is left alone, and so is a
        common period of one step (a 1 ms timer, or 1 kHz wheel samples).
        """
        common = self._common_steps(rtf)
        if common is None:           # no fixed phase (a sample waits at most a step)
            return target
        div = self.dividers['wheel']
        phase = (target - centre - (self.steps + div.steps_to_next)) % common
        ticks, least = self._phase
        ticks, least = ticks + 1, min(least, phase)
        if ticks < PHASE_WINDOW_TICKS:
            self._phase = (ticks, least)
            return target
        self._phase = (0, math.inf)
        if least <= 0.5:
            return target
        wall0, steps0 = self._anchor
        self._anchor = (wall0 + least * self.dt / rtf, steps0)
        self.phase_shifts += 1
        return target - least

    def wheel_published(self, age_s):
        """A wheel sample went out ``age_s`` (wall) after it fell due (the node measures it):
        the window of :meth:`status`'s ``wheel_publish_age_*``."""
        count, total, most = self._age
        self._age = (count + 1, total + age_s, max(most, age_s))

    # -- commands -------------------------------------------------------------------------
    def actuator(self, now_ns):
        """(force N, pressure setpoint kPa or None) for the next step, after the watchdog:
        the selected command drives the plant; a timed-out force falls back to 0, a timed-out
        pressure setpoint to None (held)."""
        force = self.channels['force'].current(now_ns)
        setpoint = self.channels['pressure'].current(now_ns)
        if self.actuation == 'force':
            return (0.0 if force is None else force), None
        if self.actuation == 'pressure':
            return 0.0, (None if setpoint is None else setpoint * 1e-3)
        return 0.0, None

    # -- stepping -------------------------------------------------------------------------
    def advance(self, n, now_ns=0, wall_s=None):
        """Advance the plant by ``n`` internal steps; return the :class:`Sample` list of every
        stream that fell due, in step order.

        Stamps: with ``publish_clock`` the simulated time of the sample; else the node clock,
        ``now_ns`` being its time now, each step ``internal_step_s / real_time_factor`` of
        wall time after the one before. With ``wall_s`` (the steady-clock time of this tick,
        the one given to :meth:`steps_due`) a step is stamped with the time it fell due on
        the wall-clock lock, carried over to the node clock at ``now_ns``: a stream's stamps
        are then evenly spaced whatever the jitter of the ticks (the estimator's
        discretisation is reused, not recomputed per step length), and a late tick shows as
        the samples' age. Without it (or before the lock), the n steps are spread back over
        the wall time they represent, ending now.
        """
        n = int(n)
        if n <= 0:
            return []
        dt, i0 = self.dt, self.steps
        # Load at the start of each step (held over it, as core.simulation.simulate does) and
        # at the end of the last one (what the load cell reads at the last stamp).
        loads = np.asarray(self.load((i0 + np.arange(n + 1)) * dt), dtype=float).tolist()
        speeds = np.atleast_1d(self.speed((i0 + np.arange(n)) * dt)).tolist()
        if self.clock_mode:
            base_ns, step_ns = 0, self.dt_ns
        else:
            rtf = self.values['real_time_factor']
            step_ns = self.dt_ns / rtf
            if wall_s is not None and self._anchor is not None:
                wall0, steps0 = self._anchor
                base_ns = now_ns + round((wall0 - wall_s - steps0 * dt / rtf) * NS)
            else:
                base_ns = now_ns - round((i0 + n) * step_ns)
        plant, terrain, noise, std = self.plant, self.terrain, self._noise, self.noise_std
        div = self.dividers
        wheel, defl, load_div = div['wheel'], div['deflection'], div['load']
        pres, truth, speed = div['pressure'], div['truth'], div['speed']
        rows = self._truth_rows
        out = []
        for k in range(n):
            i = i0 + k
            if terrain.next_time_s <= i * dt + 1e-12:
                self._scripted_terrain(terrain.due(i * dt))
            force, setpoint = self.actuator(base_ns + round(i * step_ns))
            plant.step(dt, loads[k], force, setpoint, speeds[k])
            self.force_n = force
            self.steps = i + 1
            stamp = base_ns + round(self.steps * step_ns)
            x = plant.x
            if rows is not None:
                rows.append((self.steps * dt, *x.tolist(), plant.contact_force(force),
                             int(plant.in_contact), plant.pressure_kpa * 1e3, force))
            if wheel.tick():
                out.append(Sample('wheel', stamp, (
                    x[0] + noise['wheel_position'].sample(std[0]),
                    x[3] + noise['wheel_velocity'].sample(std[1]))))
            if defl.tick():
                out.append(Sample('deflection', stamp, (
                    x[0] - x[1] + noise['deflection_position'].sample(std[2]),
                    x[3] - x[4] + noise['deflection_velocity'].sample(std[3]))))
            if load_div.tick():
                out.append(Sample('load', stamp, loads[k + 1] + noise['load'].sample(std[4])))
                # What the actuator's load cell reads: the force applied over the step done.
                out.append(Sample('actuator_force', stamp,
                                  force + noise['actuator_force'].sample(std[6])))
            if pres.tick():
                out.append(Sample('pressure', stamp, (
                    plant.pressure_kpa * 1e3 + noise['pressure'].sample(std[5]),
                    std[5] * std[5])))
            if truth.tick():
                out.append(Sample('truth', stamp, self.truth()))
            if speed.tick():
                out.append(Sample('speed', stamp, speeds[k]))
        return out

    def flush_truth_log(self):
        """Append the truth rows of the steps done since the last call to ``truth_log_file``
        (one row per plant step, :data:`TRUTH_LOG_COLUMNS`); return how many."""
        rows = self._truth_rows
        if not rows:
            return 0
        with open(self.truth_log_file, 'a', encoding='utf-8', newline='') as stream:
            csv.writer(stream).writerows(rows)
        count = len(rows)
        self.truth_log_rows += count
        rows.clear()
        return count

    def _scripted_terrain(self, profiles):
        for profile in profiles:
            reason = self._set_soil_profile(profile)
            if reason:
                self.last_terrain_error = reason

    def elements(self):
        """Model elements at the current state (cached while patch and pressure are unchanged)."""
        plant = self.plant
        key = (plant.pressure_kpa, plant.patch_deflection_m)
        if key != self._elements_key or plant.config is not self._elements_config:
            self._elements = plant.elements()
            self._elements_key = key
            self._elements_config = plant.config   # a reference: compared by identity
        return self._elements

    def truth(self):
        """The :class:`Truth` of the current state.

        The tyre's effort is the plant's contact force Kt (Zw - Zs) + Ct (Zw' - Zs') + fa
        under the actuator force of the last step (doc/model.md §3, unilateral contact): 0
        while the wheel is airborne, never negative with unilateral contact.
        """
        plant = self.plant
        x = plant.x
        e = self.elements()
        tyre = plant.contact_force(self.force_n)
        soil = e.ks * (x[1] - x[2]) + e.cs * (x[4] - x[5])
        subsoil = e.kss * x[2] + e.css * x[5]
        return Truth([x[0], x[1], x[2]], [x[3], x[4], x[5]], [tyre, soil, subsoil],
                     float(x[1]), float(x[0] - x[1]), float(e.soil_stiffness),
                     plant.pressure_kpa * 1e3, tyre, bool(plant.in_contact))

    # -- diagnostics ----------------------------------------------------------------------
    def status(self, wall_s, publishers):
        """(level 'ok'/'warn', message, values) of the diagnostics at wall time ``wall_s``.

        ``publishers`` maps 'force' and 'pressure' to the number of publishers on that
        command topic. The achieved rates are over the wall time since the last call.
        """
        v = self.values
        t0, steps0, sim0 = self._diag_mark
        if wall_s > t0:
            self._rates = ((self.steps - steps0) / (wall_s - t0),
                           (self.sim_time_ns - sim0) / NS / (wall_s - t0))
        self._diag_mark = (wall_s, self.steps, self.sim_time_ns)
        count, total, most = self._age
        self._age = (0, 0.0, 0.0)
        problems = [f'{count} publishers on the {name} command topic'
                    for name, count in publishers.items() if count > 1]
        active = self.channels.get(self.actuation)
        if active is not None and active.state == 'timeout':
            problems.append(f'{self.actuation} command timed out (watchdog: passive)')
        if self.last_terrain_error:
            problems.append(f'scripted terrain change failed: {self.last_terrain_error}')
        plant = self.plant
        if not plant.in_contact:
            problems.append(f'wheel airborne (lift-off {plant.lift_offs}): the tyre has left '
                            'the soil')
        values = {
            'sim_time_s': self.sim_time_s, 'steps': self.steps,
            'achieved_step_rate_hz': float(self._rates[0]),
            'achieved_real_time_factor': float(self._rates[1]),
            'real_time_factor': float(v['real_time_factor']), 'overruns': self.overruns,
            'phase_shifts': self.phase_shifts, 'ticks': self.ticks, 'paused': v['paused'],
            'lead_s': self.lead_s, 'waited_s': self.waited_s,
            'wheel_publish_age_mean_ms': total / count * 1e3 if count else None,
            'wheel_publish_age_max_ms': most * 1e3 if count else None,
            'plant': v['plant'],
            'tyre': v['tyre'], 'soil_profile': self.plant.config.soil.name,
            'terrain_changes': self.terrain_changes,
            'pending_terrain_changes': len(self.terrain.pending),
            'actuation': self.actuation, 'tyre_pressure_kpa': float(self.plant.pressure_kpa),
            'load_n': float(self.load(self.sim_time_s)),
            'sinkage_m': plant.sinkage_m, 'deflection_m': plant.deflection_m,
            'contact': v['contact'], 'subsoil_damping': v['subsoil_damping'],
            'in_contact': bool(plant.in_contact), 'lift_offs': plant.lift_offs,
            'contact_force_n': float(plant.contact_force(self.force_n)),
            'truth_log_rows': self.truth_log_rows,
            'speed_mps': float(self.speed(self.sim_time_s)),
            'patch_time_constant_s': plant.patch_time_constant(self.speed(self.sim_time_s)),
        }
        for name, channel in self.channels.items():
            values[f'{name}_command_publishers'] = publishers[name]
            values[f'{name}_command_watchdog'] = channel.state
            values[f'{name}_command_accepted'] = channel.accepted
            values[f'{name}_command_timeouts'] = channel.timeouts
            values[f'{name}_command_rejected'] = channel.rejected_total
            for reason in REJECTION_REASONS:
                values[f'{name}_command_rejected_{reason}'] = channel.rejections[reason]
            values[f'{name}_command_last_rejection'] = channel.last_reason
        return ('warn' if problems else 'ok'), ('; '.join(problems) or 'running'), values
