"""Closed-loop simulation of the core plant with the PID, step metrics, and gain tuning.

Like the paper's Fig. 8 (Emam et al. 2011 tuned Kp, Ki, Kd with Simulink Response
Optimization against segment bounds on the step response), :func:`tune` searches the gains
with ``scipy.optimize.differential_evolution`` (seeded, on log10 gains) so that the
deflection step response meets bounds on overshoot, rise time and settling time, for a
chosen soil, plant (``paper`` | ``pressure``) and actuation (``force`` | ``pressure``). The
loop is closed on the true plant states, as the paper tuned on the model.

The step is the paper's: the wheel load goes from 0 to F at t = 0 on the unloaded wheel.
"""

from collections import deque
from dataclasses import dataclass, field
import csv
import math
import time

import numpy as np

from .errors import ParameterError
from .params import check
from .pid import ControllerConfig, PidConfig, PressureMapping, SinkageController
from .plant import ACTUATIONS, Plant, PlantConfig

#: The actuations a controller drives: the plant's, less 'none'.
CONTROLLED_ACTUATIONS = tuple(a for a in ACTUATIONS if a != 'none')


@dataclass(frozen=True)
class StepConstraints:
    """Segment bounds on a step response (the paper's Fig. 8 bounds, as parameters).

    ``max_overshoot``: peak above the final value as a fraction of the final value;
    ``max_rise_time_s``: 10-90 % rise time; ``max_settling_time_s``: last entry into the band
    of +-``settling_band`` (fraction of the final value) around the final value.
    """

    max_overshoot: float = 0.10
    max_rise_time_s: float = 0.3
    max_settling_time_s: float = 1.5
    settling_band: float = 0.02

    def __post_init__(self):
        check('StepConstraints', 'max_overshoot', self.max_overshoot, 0.0, 10.0)
        check('StepConstraints', 'max_rise_time_s', self.max_rise_time_s, 0.0, 1e4,
              low_open=True)
        check('StepConstraints', 'max_settling_time_s', self.max_settling_time_s, 0.0, 1e4,
              low_open=True)
        check('StepConstraints', 'settling_band', self.settling_band, 0.0, 0.5, low_open=True)

    def margins(self, metrics):
        """Bound minus metric for each constraint (>= 0: met), in the metric's unit."""
        return {'overshoot': self.max_overshoot - metrics.overshoot,
                'rise_time_s': self.max_rise_time_s - metrics.rise_time_s,
                'settling_time_s': self.max_settling_time_s - metrics.settling_time_s}


#: Default bounds per actuation: the force loop is mechanical (sub-second); the pressure loop
#: is limited by the CTIS (10 kPa/s: 276 -> 110 kPa takes at least 17 s).
DEFAULT_CONSTRAINTS = {
    'force': StepConstraints(0.20, 0.3, 3.0, 0.02),
    'pressure': StepConstraints(0.10, 25.0, 35.0, 0.02),
}

#: Shipped default gains (Kp N/m, Ki N/(m s), Kd N s/m), from :func:`tune` with its defaults
#: (seed 0) on dry sand LLL, FEDA at 276 kPa and 16 929 N (``tyre-soil tune``, doc/controller.md):
#: ``force``: paper plant, force actuation; ``pressure``: pressure plant, pressure actuation
#: (Kd fixed at 0: the CTIS lag and rate limit make a derivative term useless).
DEFAULT_GAINS = {'force': (1409.0, 3.7601e6, 20.01), 'pressure': (3392.1, 9.7702e5, 0.0)}

#: Default horizon and step of the tuning simulations per actuation (s).
DEFAULT_HORIZON = {'force': (5.0, 2e-3), 'pressure': (45.0, 0.02)}


@dataclass
class StepMetrics:
    """Overshoot (fraction), 10-90 % rise time, settling time (s), final and peak values."""

    overshoot: float
    rise_time_s: float
    settling_time_s: float
    final: float
    peak: float
    settled: bool

    def as_dict(self):
        """Plain dict (for printing)."""
        return dict(self.__dict__)


def step_metrics(time_s, y, band=0.02, final=None, final_window=0.1):
    """Step-response metrics of ``y(t)`` starting from 0.

    ``final`` defaults to the mean of the last ``final_window`` fraction of the record. The
    settling time is the time after which |y - final| stays within band * |final|; a record
    that leaves the band in its final window is reported as not settled (settling time =
    record length). A non-finite or zero final value gives infinite metrics.
    """
    t = np.asarray(time_s, dtype=float)
    y = np.asarray(y, dtype=float)
    tail = t >= t[-1] - final_window * (t[-1] - t[0])
    if final is None:
        final = float(np.mean(y[tail]))
    if not (np.all(np.isfinite(y)) and math.isfinite(final)) or final == 0.0:
        return StepMetrics(math.inf, math.inf, math.inf, final, math.inf, False)
    sign = math.copysign(1.0, final)
    ys = y * sign
    f = abs(final)
    peak = float(np.max(ys))
    overshoot = max(peak - f, 0.0) / f
    above10 = np.nonzero(ys >= 0.1 * f)[0]
    above90 = np.nonzero(ys >= 0.9 * f)[0]
    rise = (float(t[above90[0]] - t[above10[0]]) if above10.size and above90.size
            else math.inf)
    outside = np.nonzero(np.abs(ys - f) > band * f)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] + 1 >= t.size:
        settling = math.inf
    else:
        settling = float(t[outside[-1] + 1] - t[0])
    settled = outside.size == 0 or not tail[outside[-1]]
    if not settled:
        settling = math.inf
    return StepMetrics(overshoot, rise, settling, final, peak * sign, settled)


@dataclass
class LoopResult:
    """Named time series of a closed-loop (or passive) run; SI units, pressure in kPa."""

    time_s: np.ndarray
    sinkage_m: np.ndarray
    deflection_m: np.ndarray
    load_N: np.ndarray
    actuator_force_N: np.ndarray
    force_command_N: np.ndarray
    pressure_kPa: np.ndarray
    pressure_setpoint_kPa: np.ndarray
    diverged: bool = False

    COLUMNS = ('time_s', 'sinkage_m', 'deflection_m', 'load_N', 'actuator_force_N',
               'force_command_N', 'pressure_kPa', 'pressure_setpoint_kPa')

    def to_csv(self, path):
        """Write the columns to CSV with a header row."""
        data = np.column_stack([getattr(self, n) for n in self.COLUMNS])
        with open(path, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream)
            writer.writerow(self.COLUMNS)
            for row in data:
                writer.writerow([f'{v:.9g}' for v in row])

    def final(self, name, window_s=1.0):
        """Mean of a column over the last ``window_s`` seconds."""
        values = getattr(self, name)
        return float(np.mean(values[self.time_s >= self.time_s[-1] - window_s]))

    def peak(self, name):
        """Maximum of a column."""
        return float(np.max(getattr(self, name)))


def controller_config(gains, actuation='force', plant_config=None, limits=(-5e4, 5e4),
                      **pid_options):
    """A :class:`ControllerConfig` for gains (kp, ki, kd) and an actuation.

    The pressure mapping uses the plant's tyre, CTIS and nominal pressure.
    """
    kp, ki, kd = (float(g) for g in gains)
    pid = PidConfig(kp=kp, ki=ki, kd=kd, output_min=limits[0], output_max=limits[1],
                    **pid_options)
    mapping = PressureMapping()
    if plant_config is not None:
        mapping = PressureMapping(tyre=plant_config.tyre, ctis=plant_config.ctis,
                                  nominal_pressure_kpa=plant_config.pressure_kpa)
    return ControllerConfig(pid=pid, actuation=actuation, mapping=mapping,
                            pressure_rate_kpa_per_s=mapping.ctis.max_rate_kpa_per_s)


def run_loop(plant_config: PlantConfig, control=None, duration_s=3.0, dt=2e-3,
             load=None, diverge_m=2.0, delay_s=0.0, deaf_s=0.0, actuator_check=None):
    """Simulate the plant under a load with a :class:`ControllerConfig` (None: passive).

    ``load`` is a callable F(t) (default: the step 0 -> nominal load at t = 0). The
    controller sees the true sinkage, deflection and load at the start of each step and its
    command is held over the step (ZOH). ``delay_s`` (rounded to whole steps) is the loop's
    latency, measurement to actuator (on topics: the sensor, estimator, controller and DDS
    delays): a command reaches the plant that much later, the plant being passive (zero
    force, the current pressure) before the first one arrives. The run stops early
    (``diverged``) if |Zw| exceeds ``diverge_m``; the remaining samples repeat the last state.

    ``deaf_s``: the plant ignores every command until then (passive, as before the first
    one arrives): a command link not yet delivering. ``actuator_check``: an
    :class:`~tyre_soil_ros.core.actuator.ActuatorCheck` fed with the commands and the force
    applied over each step (the plant's measurement, stamped at the step's end); its
    :meth:`~tyre_soil_ros.core.actuator.ActuatorCheck.limits` confine the controller's force.
    """
    check('run_loop', 'duration_s', duration_s, 0.0, 1e5, low_open=True)
    check('run_loop', 'dt', dt, 0.0, 1.0, low_open=True)
    check('run_loop', 'delay_s', delay_s, 0.0, 10.0)
    check('run_loop', 'deaf_s', deaf_s, 0.0, 1e5)
    if load is None:
        load_n = plant_config.nominal_load_n

        def load(t):
            return load_n
    plant = Plant(plant_config)
    ctrl = SinkageController(control) if control is not None else None
    steps = int(round(duration_s / dt))
    rows = np.zeros((steps + 1, 8))
    force = command = 0.0
    setpoint = plant.pressure_kpa
    in_flight = deque([(0.0, None if ctrl is None or ctrl.config.actuation == 'force'
                        else plant.pressure_kpa)] * int(round(delay_s / dt)))
    diverged = False
    for i in range(steps + 1):
        t = i * dt
        f_load = float(load(t))
        if ctrl is not None:
            t_ns = int(round(t * 1e9))
            limits = None if actuator_check is None else actuator_check.limits(t_ns)
            cmd = ctrl.update(plant.sinkage_m, plant.deflection_m, f_load, dt, limits=limits)
            command = cmd.force_n
            if actuator_check is not None:
                actuator_check.commanded(t_ns, cmd.force_n)
            if ctrl.config.actuation == 'force':
                in_flight.append((cmd.force_n, None))
            else:
                in_flight.append((0.0, cmd.pressure_kpa))
            force, setpoint = in_flight.popleft()
            if t < deaf_s:
                force, setpoint = 0.0, None
        rows[i] = (t, plant.sinkage_m, plant.deflection_m, f_load, force, command,
                   plant.pressure_kpa, plant.pressure_kpa if setpoint is None else setpoint)
        if i == steps:
            break
        plant.step(dt, f_load, force, setpoint)
        if actuator_check is not None:
            actuator_check.measured(int(round((t + dt) * 1e9)), force)   # received at once
        if not abs(plant.x[0]) < diverge_m:
            rows[i + 1:] = rows[i]
            rows[i + 1:, 0] = np.arange(i + 1, steps + 1) * dt
            diverged = True
            break
    return LoopResult(*rows.T, diverged=diverged)


@dataclass
class TuningResult:
    """Gains found, the metrics and margins of the tuned response, and what it cost."""

    gains: tuple
    metrics: StepMetrics
    margins: dict
    constraints: StepConstraints
    feasible: bool
    initial_gains: tuple
    initial_metrics: StepMetrics
    evaluations: int
    seconds: float
    objective: float
    setup: dict = field(default_factory=dict)


def evaluate(gains, plant_config, actuation, constraints, duration_s, dt, limits,
             delay_s=0.0, **pid_opt):
    """(metrics, result) of the deflection step response with the given gains."""
    result = run_loop(plant_config, controller_config(gains, actuation, plant_config, limits,
                                                      **pid_opt), duration_s, dt,
                      delay_s=delay_s)
    if result.diverged:
        return StepMetrics(math.inf, math.inf, math.inf, math.nan, math.inf, False), result
    return step_metrics(result.time_s, result.deflection_m, constraints.settling_band), result


def _growing(result):
    """True if the run diverged or the deflection's oscillation grows over its last half
    (RMS about the mean of the last half, last quarter against the third; 5 % allowance)."""
    if result.diverged:
        return True
    y = result.deflection_m
    n = y.size // 4
    if n < 2:
        raise ParameterError('delay_margin: the run is too short to judge its growth')
    d = y[2 * n:] - np.mean(y[2 * n:])
    third, fourth = (float(np.sqrt(np.mean(d[:n] ** 2))), float(np.sqrt(np.mean(d[n:] ** 2))))
    return fourth > 1.05 * third and fourth > 1e-9


def delay_margin(plant_config: PlantConfig, gains, actuation='force', *, max_delay_s=0.25,
                 resolution_s=1e-3, coarse_s=0.01, duration_s=10.0, dt=1e-3, **pid_opt):
    """The loop latency at which the closed loop turns unstable, s (``math.inf``: stable up
    to ``max_delay_s``).

    The step response of :func:`run_loop` with the latency ``delay_s`` is judged growing or
    not (diverged, or the deflection's oscillation larger over the last quarter of the run
    than over the third). The loop is simulated without output limits: a saturated
    unstable loop settles into a bounded limit cycle instead of growing. The first growing
    latency on a grid of ``coarse_s`` is found, then the boundary below it is bisected to
    ``resolution_s``; a loop already growing without latency gives 0.0.
    """
    check('delay_margin', 'max_delay_s', max_delay_s, 0.0, 10.0, low_open=True)
    check('delay_margin', 'resolution_s', resolution_s, 0.0, max_delay_s, low_open=True)
    check('delay_margin', 'coarse_s', coarse_s, resolution_s, max_delay_s)
    control = controller_config(gains, actuation, plant_config, (-1e12, 1e12), **pid_opt)

    def growing(delay):
        return _growing(run_loop(plant_config, control, duration_s, dt, delay_s=delay,
                                 diverge_m=10.0))
    if growing(0.0):
        return 0.0
    grid = np.linspace(0.0, max_delay_s, int(math.ceil(max_delay_s / coarse_s)) + 1)
    first = next((i for i, d in enumerate(grid[1:], 1) if growing(float(d))), None)
    if first is None:
        return math.inf
    lo, hi = float(grid[first - 1]), float(grid[first])
    while hi - lo > resolution_s:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if growing(mid) else (mid, hi)
    return hi


def _objective(metrics, constraints):
    """Violations dominate (weight 100 per unit of relative violation), then settling time."""
    if not metrics.settled or not math.isfinite(metrics.rise_time_s):
        return 1e6
    violation = (max(metrics.overshoot - constraints.max_overshoot, 0.0)
                 / max(constraints.max_overshoot, 1e-3)
                 + max(metrics.rise_time_s - constraints.max_rise_time_s, 0.0)
                 / constraints.max_rise_time_s
                 + max(metrics.settling_time_s - constraints.max_settling_time_s, 0.0)
                 / constraints.max_settling_time_s)
    return 100.0 * violation + metrics.settling_time_s / constraints.max_settling_time_s \
        + 0.1 * metrics.overshoot


def tune(plant_config: PlantConfig, actuation='force', constraints=None, *,
         initial_gains=(1e5, 1e6, 0.0), bounds=None, derivative=None, duration_s=None,
         dt=None, limits=(-5e4, 5e4), seed=0, maxiter=None, popsize=6,
         refresh_tolerance=1e-2, delay_s=0.0, **pid_opt):
    """Search (Kp, Ki, Kd) so the deflection step response meets ``constraints``.

    ``bounds``: log10 ranges ((lo, hi) for Kp, Ki[, Kd]); ``derivative=False`` fixes Kd = 0
    (default: True for force, False for pressure actuation). Uses
    ``scipy.optimize.differential_evolution`` with ``seed`` (deterministic), no polishing,
    ``maxiter`` generations (default 8). ``delay_s``: the loop latency the step responses
    are simulated with (:func:`run_loop`; tune for the latency the loop will have, then check
    the margin beyond it with :func:`delay_margin`). The pressure
    plant is simulated with a coefficient ``refresh_tolerance`` of 1 % (instead of 1e-4) to
    keep a run near a minute; the final metrics are evaluated the same way. Returns a
    :class:`TuningResult` with the margins (bound - metric).
    """
    if actuation not in CONTROLLED_ACTUATIONS:
        raise ParameterError(f'tune: actuation {actuation!r}; expected one of '
                             f'{CONTROLLED_ACTUATIONS}')
    if derivative is None:
        derivative = actuation == 'force'
    if maxiter is None:
        maxiter = 8
    if plant_config.kind == 'pressure':
        plant_config = plant_config.with_(refresh_tolerance=max(
            plant_config.refresh_tolerance, refresh_tolerance))
    constraints = constraints or DEFAULT_CONSTRAINTS[actuation]
    horizon, step = DEFAULT_HORIZON[actuation]
    duration_s = duration_s or horizon
    dt = dt or step
    if bounds is None:
        bounds = ((3.0, 7.0), (3.0, 8.0), (1.0, 5.0)) if actuation == 'force' else \
            ((2.0, 6.0), (2.0, 6.0), (0.0, 4.0))
    bounds = list(bounds[:3 if derivative else 2])
    count = [0]
    start = time.monotonic()

    def gains_of(z):
        return (10 ** z[0], 10 ** z[1], 10 ** z[2] if derivative else 0.0)

    def cost(z):
        count[0] += 1
        metrics, _ = evaluate(gains_of(z), plant_config, actuation, constraints, duration_s,
                              dt, limits, delay_s, **pid_opt)
        return _objective(metrics, constraints)

    # Imported here: scipy.optimize costs the controller node (which only needs the default
    # gains of this module) about half a second of start-up (bench/bench_startup.py).
    from scipy.optimize import differential_evolution
    found = differential_evolution(cost, bounds, seed=seed, maxiter=maxiter, popsize=popsize,
                                   tol=1e-3, polish=False, init='sobol')
    gains = gains_of(found.x)
    metrics, _ = evaluate(gains, plant_config, actuation, constraints, duration_s, dt, limits,
                          delay_s, **pid_opt)
    initial, _ = evaluate(initial_gains, plant_config, actuation, constraints, duration_s, dt,
                          limits, delay_s, **pid_opt)
    margins = constraints.margins(metrics)
    return TuningResult(gains=gains, metrics=metrics, margins=margins, constraints=constraints,
                        feasible=all(m >= 0.0 for m in margins.values()),
                        initial_gains=tuple(float(g) for g in initial_gains),
                        initial_metrics=initial, evaluations=count[0] + 2,
                        seconds=time.monotonic() - start, objective=float(found.fun),
                        setup={'soil': plant_config.soil.name, 'plant': plant_config.kind,
                               'actuation': actuation, 'duration_s': duration_s, 'dt': dt,
                               'limits': tuple(limits), 'seed': seed, 'delay_s': delay_s})
