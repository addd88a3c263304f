"""Load scenarios and time-domain simulation with a named-column result.

A simulation steps a :class:`~tyre_soil_ros.core.plant.Plant` with a fixed dt under a load
scenario and, optionally, a controller callback, and returns a :class:`SimulationResult`
(named time series, in the spirit of python-control's ``TimeResponseData``).
"""

import csv
from dataclasses import dataclass, fields
import math

import numpy as np

from .errors import ParameterError
from .params import check

SCENARIOS = ('constant', 'step', 'ramp', 'rough')
SPEED_SCENARIOS = ('constant', 'step', 'profile')


def _check_kind(owner, kind, choices):
    if kind not in choices:
        raise ParameterError(f'{owner}.kind = {kind!r}; expected one of {choices}')


def _constant_or_step(kind, t, value, initial, start_time_s):
    """``value`` for all t (``constant``), or ``initial`` before ``start_time_s`` and
    ``value`` from it (``step``); t an array."""
    if kind == 'constant':
        return np.full_like(t, value)
    return np.where(t >= start_time_s, value, initial)


def _scalar_or_array(out):
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class SpeedScenario:
    """The vehicle's forward speed v(t) in m/s (>= 0; 0 is a stationary wheel).

    * ``constant``: v = speed_mps for all t.
    * ``step``: initial_speed_mps before start_time_s, speed_mps after.
    * ``profile``: a drive: ``points`` ((time s, speed m/s), ...) with strictly increasing
      times, linear between them (acceleration and braking), the first speed before the
      first point and the last after the last one.
    """

    kind: str = 'constant'
    speed_mps: float = 0.0
    initial_speed_mps: float = 0.0
    start_time_s: float = 0.0
    points: tuple = ()

    def __post_init__(self):
        _check_kind('SpeedScenario', self.kind, SPEED_SCENARIOS)
        for name in ('speed_mps', 'initial_speed_mps'):
            check('SpeedScenario', name, getattr(self, name), 0.0, 1e3)
        check('SpeedScenario', 'start_time_s', self.start_time_s, 0.0, 1e7)
        points = tuple((float(t), float(v)) for t, v in self.points)
        for i, (t, v) in enumerate(points):
            check('SpeedScenario', f'points[{i}] time_s', t, 0.0, 1e7)
            check('SpeedScenario', f'points[{i}] speed_mps', v, 0.0, 1e3)
            if i and t <= points[i - 1][0]:
                raise ParameterError(f'SpeedScenario.points[{i}]: time {t:g} s must be after '
                                     f'the previous point\'s {points[i - 1][0]:g} s')
        if self.kind == 'profile' and not points:
            raise ParameterError("SpeedScenario.points is empty; kind 'profile' needs at "
                                 'least one (time_s, speed_mps) point')
        object.__setattr__(self, 'points', points)

    def __call__(self, t):
        """v(t) in m/s (t in s; scalar or array)."""
        t = np.asarray(t, dtype=float)
        if self.kind == 'profile':
            times, speeds = zip(*self.points)
            return _scalar_or_array(np.interp(t, times, speeds))
        return _scalar_or_array(_constant_or_step(
            self.kind, t, self.speed_mps, self.initial_speed_mps, self.start_time_s))


@dataclass(frozen=True)
class LoadScenario:
    """Vertical wheel load F(t) in N.

    * ``constant``: F = load_n for all t.
    * ``step``: initial_load_n before start_time_s, load_n after (the paper's step input).
    * ``ramp``: from initial_load_n at start_time_s to load_n at start_time_s + ramp_time_s
      (the paper's ramp input of the soil model).
    * ``rough``: load_n plus road roughness: a sum of ``roughness_components`` sinusoids
      between 0.5 and 20 Hz with seeded random phases whose RMS is roughness_rms_n.
    """

    kind: str = 'step'
    load_n: float = 16_929.0
    initial_load_n: float = 0.0
    start_time_s: float = 0.0
    ramp_time_s: float = 1.0
    roughness_rms_n: float = 500.0
    roughness_components: int = 8
    seed: int = 0

    def __post_init__(self):
        _check_kind('LoadScenario', self.kind, SCENARIOS)
        check('LoadScenario', 'load_n', self.load_n, 0.0, 1e7)
        check('LoadScenario', 'initial_load_n', self.initial_load_n, 0.0, 1e7)
        check('LoadScenario', 'start_time_s', self.start_time_s, 0.0, 1e7)
        check('LoadScenario', 'ramp_time_s', self.ramp_time_s, 0.0, 1e7, low_open=True)
        check('LoadScenario', 'roughness_rms_n', self.roughness_rms_n, 0.0, 1e6)
        rng = np.random.default_rng(self.seed)
        count = max(int(self.roughness_components), 1)
        freqs = np.geomspace(0.5, 20.0, count)
        object.__setattr__(self, '_freqs', freqs)
        object.__setattr__(self, '_phases', rng.uniform(0.0, 2.0 * np.pi, count))
        object.__setattr__(self, '_amp', self.roughness_rms_n * math.sqrt(2.0 / count))

    def __call__(self, t):
        """F(t) in N (t in s; scalar or array)."""
        t = np.asarray(t, dtype=float)
        if self.kind in ('constant', 'step'):
            out = _constant_or_step(self.kind, t, self.load_n, self.initial_load_n,
                                    self.start_time_s)
        elif self.kind == 'ramp':
            frac = np.clip((t - self.start_time_s) / self.ramp_time_s, 0.0, 1.0)
            out = self.initial_load_n + frac * (self.load_n - self.initial_load_n)
        else:
            waves = np.sin(2 * np.pi * self._freqs * t[..., None] + self._phases).sum(-1)
            out = np.maximum(self.load_n + self._amp * waves, 0.0)
        return _scalar_or_array(out)


@dataclass
class SimulationResult:
    """Named time series of one simulation (SI units; columns in CSV order)."""

    time_s: np.ndarray
    wheel_m: np.ndarray
    soil_m: np.ndarray
    subsoil_m: np.ndarray
    wheel_mps: np.ndarray
    soil_mps: np.ndarray
    subsoil_mps: np.ndarray
    deflection_m: np.ndarray
    sinkage_m: np.ndarray
    load_N: np.ndarray
    actuator_force_N: np.ndarray
    pressure_kPa: np.ndarray
    pressure_setpoint_kPa: np.ndarray
    soil_stiffness_N_per_m: np.ndarray

    @classmethod
    def columns(cls):
        """Column names, in order."""
        return [f.name for f in fields(cls)]

    def to_csv(self, path):
        """Write all columns to a CSV file with a header row."""
        names = self.columns()
        data = np.column_stack([getattr(self, n) for n in names])
        with open(path, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream)
            writer.writerow(names)
            for row in data:
                writer.writerow([f'{v:.9g}' for v in row])

    def final(self, name, window_s=0.5):
        """Mean of a column over the last ``window_s`` seconds (a steady-state value)."""
        values = getattr(self, name)
        return float(np.mean(values[self.time_s >= self.time_s[-1] - window_s]))

    def peak(self, name):
        """Maximum of a column."""
        return float(np.max(getattr(self, name)))


def simulate(plant, duration_s, dt, load, controller=None, terrain=None, speed=None):
    """Step ``plant`` for ``duration_s`` at fixed ``dt`` under ``load`` (a callable of t).

    ``controller(t, dt, plant)`` returns ``(force_n, pressure_setpoint_kpa_or_None)`` and is
    called before every step with the current (true) state of the plant; ``None`` means
    passive. ``terrain`` is an optional list of ``(time_s, PlantConfig)`` switches.
    ``speed`` is an optional callable v(t) in m/s (e.g. a :class:`SpeedScenario`), held over
    each step like the load; ``None`` is a stationary wheel.
    """
    check('simulate', 'duration_s', duration_s, 0.0, 1e6, low_open=True)
    check('simulate', 'dt', dt, 0.0, 1.0, low_open=True)
    steps = int(round(duration_s / dt))
    rows = np.zeros((steps + 1, 14))
    switches = sorted(terrain or [], key=lambda item: item[0])
    force, setpoint = 0.0, None

    def record(i, t, f_load):
        x = plant.x
        rows[i, :13] = (t, x[0], x[1], x[2], x[3], x[4], x[5], x[0] - x[1], x[1], f_load,
                        force, plant.pressure_kpa,
                        plant.pressure_kpa if setpoint is None else setpoint)
        rows[i, 13] = plant.soil_stiffness()

    for i in range(steps):
        t = i * dt
        while switches and switches[0][0] <= t + 1e-12:
            plant.set_config(switches.pop(0)[1])
        f_load = load(t)
        if controller is not None:
            force, setpoint = controller(t, dt, plant)
        record(i, t, f_load)
        plant.step(dt, f_load, force, setpoint, 0.0 if speed is None else speed(t))
    record(steps, steps * dt, load(steps * dt))
    return SimulationResult(*rows.T)
