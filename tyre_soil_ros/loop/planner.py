"""The planner's loop logic, ROS-free: speed, load, pressure and soil estimate in, setpoint out.

:class:`PlannerLoop` holds everything of the ``planner`` node that is not ROS. Every call
takes clock readings in integer ns (the node clock) and plain values and returns a list of
actions: :class:`Output` (a setpoint for ``command/tyre_pressure`` with its prediction and
speed advisory) and :class:`~tyre_soil_ros.loop.controller.Event` (a line to log).

The decision (:meth:`PlannerLoop.decide`, on the node's timer): the target is
``core.mobility.optimise`` of the estimated soil (Bekker k, n), the load and the decision
speed; before any soil estimate it is the tyre's measured pressure, clamped into the limits
of the speed (``core.mobility.admissible_interval``). The decision speed is the measured one
plus ``speed_margin_kmh`` (capped at the table's fastest setting); missing or stale
(``speed_timeout_s``) it is the fastest setting (the conservative answer: highest p_min).
The setpoint moves towards the target at ``pressure_rate_kpa_per_s``
(:class:`~tyre_soil_ros.core.pid.RateLimiter`, as the controller's), but never outside the
admissible interval of the decision speed: a rise that p_min(v) or the deflection limit
demands (or a fall a tightened upper limit demands) is commanded at once. A decision that
fails (no admissible pressure at this load and speed, a non-positive load) holds the last
setpoint and is counted. No command is output until the tyre's pressure has been measured.

Parameters: :meth:`PlannerLoop.check_parameters` is the node's validator. A change of a
safety limit (``core.mobility.compare_limits``; plus a lower ``speed_margin_kmh`` or a higher
``standstill_speed_mps`` or ``advisory_tolerance_kpa``) that loosens it is refused unless the
vehicle stands still: a fresh speed below ``standstill_speed_mps`` (an unknown or stale
speed is not standstill). Accepted limit changes are logged with old and new values
(:meth:`PlannerLoop.configure`) and the last of each kind is on /diagnostics.
"""

from dataclasses import dataclass
from functools import lru_cache
import math
from typing import Dict

from ..core.errors import ParameterError, ProfileError
from ..core.mobility import admissible_interval, bekker_soil, compare_limits, LimitChange
from ..core.mobility import optimise
from ..core.pid import RateLimiter
from ..core.profiles import get_profile, load_profiles
from ..schemas.planner import build_model
from .actions import Event, Status
from .limit_guard import LimitGuard

NS = 1_000_000_000
KMH = 3.6                       # km/h per m/s

#: Input rejections and failed decisions (diagnostic counters).
REASONS = ('speed_non_finite', 'speed_negative', 'speed_out_of_range', 'speed_zero_stamp',
           'speed_future_stamp', 'speed_stale_stamp', 'load_non_finite', 'load_out_of_range',
           'pressure_non_finite', 'pressure_out_of_range', 'pressure_zero_stamp',
           'pressure_future_stamp', 'pressure_stale_stamp', 'bekker_k_non_finite',
           'bekker_k_negative_sigma', 'bekker_k_flagged_invalid', 'bekker_k_out_of_range',
           'bekker_n_non_finite', 'bekker_n_negative_sigma', 'bekker_n_out_of_range',
           'sinkage_non_finite', 'sinkage_negative_sigma', 'decision_failed',
           'loosen_while_moving')


@dataclass
class Output:
    """A setpoint to publish at ``stamp_ns``: the pressure (kPa), the binding constraint, the
    prediction (name -> value, the names of ``interfaces.PLANNER_PREDICTION_NAMES`` but
    ``binding``; SI: Pa, N, m, m/s, flags 0/1) and the advisory (m/s)."""

    stamp_ns: int
    frame: str
    setpoint_kpa: float
    binding: str
    prediction: Dict[str, float]
    max_safe_speed_mps: float


@lru_cache(maxsize=1)
def _library():
    """The shipped soil library (read once)."""
    return load_profiles()


def validate(values):
    """None, or the reason the values cannot build the planner's model (no vehicle state:
    the node's validator is :meth:`PlannerLoop.check_parameters`)."""
    try:
        build_model(values)
        get_profile(values['strength_profile'], _library())
    except (ParameterError, ProfileError) as exc:
        return str(exc)
    return None


def guarded_changes(old, new):
    """The guards besides the limits, as LimitChange: a lower speed margin, a higher
    standstill threshold or a higher advisory tolerance loosens."""
    out = []
    if new['speed_margin_kmh'] != old['speed_margin_kmh']:
        out.append(LimitChange('speed_margin_kmh', old['speed_margin_kmh'],
                               new['speed_margin_kmh'],
                               new['speed_margin_kmh'] >= old['speed_margin_kmh']))
    for name in ('standstill_speed_mps', 'advisory_tolerance_kpa'):
        if new[name] != old[name]:
            out.append(LimitChange(name, old[name], new[name], new[name] <= old[name]))
    return out


class PlannerLoop(LimitGuard):
    """The planner's state and rules; see the module docstring. ``values``: the parameter
    values (:data:`tyre_soil_ros.schemas.planner.SCHEMA`)."""

    def __init__(self, values):
        self.values = dict(values)
        self.model = build_model(self.values)
        self.template = get_profile(self.values['strength_profile'], _library())
        self.rejections = {reason: 0 for reason in REASONS}
        self.last_rejection = ''
        self.speed_mps = None
        self._speed_ns = None
        self.load_n = float(self.values['nominal_load_n'])
        self._load_ns = None
        self.pressure_kpa = None                # measured
        self._pressure_ns = None
        self.bekker = {'k': None, 'n': None}    # (value, sigma, flag)
        self._soil_ns = None
        self.sinkage_m = math.nan               # estimate/sinkage, for the prediction check
        self.limiter = None                     # the setpoint; made at the first pressure
        self._decided_ns = None
        self.decision = None                    # the last core.mobility Decision
        self.binding = 'no_estimate'
        self.target_kpa = math.nan
        self.bounds = (math.nan, math.nan)
        self.decisions = 0
        self.decision_s_max = 0.0
        self._init_limit_log()
        self.last_output = None

    # -- parameters -----------------------------------------------------------------------
    validate_candidate = staticmethod(validate)

    def limit_changes(self, candidate):
        """LimitChange list from the current values to ``candidate`` (ParameterError if the
        candidate cannot build a model)."""
        new_model = build_model(candidate)
        return (compare_limits(self.model.limits, new_model.limits)
                + guarded_changes(self.values, candidate))

    def configure(self, values, now_ns):
        """Accepted parameter ``values`` (all of them); returns the events of the limit
        changes (old and new values)."""
        changes = self.limit_changes(values)
        self.values = dict(values)
        self.model = build_model(self.values)
        self.template = get_profile(self.values['strength_profile'], _library())
        if self.limiter is not None:
            self.limiter.rate = self.values['pressure_rate_kpa_per_s']
        return self.log_limit_changes(changes)

    def max_age_ns(self, source):
        """Oldest stamp (ns) accepted from ``source`` ('speed' or 'pressure')."""
        name = 'speed_timeout_s' if source == 'speed' else 'load_timeout_s'
        return int(self.values[name] * NS)

    # -- inputs ---------------------------------------------------------------------------
    def _reject(self, reason, text):
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        self.last_rejection = f'{reason}: {text}'

    def rejected(self, source, reason, text):
        """A message of ``source`` ('speed', 'load', 'pressure', 'bekker_k', 'bekker_n',
        'sinkage') failed parsing or its stamp check with ``reason``."""
        self._reject(f'{source}_{reason}', text)
        return []

    def speed(self, speed_mps, now_ns):
        """sensors/speed: forward speed (m/s) received at ``now_ns``."""
        if not math.isfinite(speed_mps):
            self._reject('speed_non_finite', f'speed {speed_mps} m/s')
        elif speed_mps < 0.0:
            self._reject('speed_negative', f'speed {speed_mps:g} m/s < 0 (forward speed '
                                           'expected)')
        elif speed_mps > self.values['max_speed_mps']:
            self._reject('speed_out_of_range', f'speed {speed_mps:g} m/s above max_speed_mps')
        else:
            self.speed_mps = float(speed_mps)
            self._speed_ns = now_ns
        return []

    def speed_stale(self, now_ns):
        """True when no valid speed arrived within ``speed_timeout_s``."""
        return self._speed_ns is None or now_ns - self._speed_ns > self.max_age_ns('speed')

    def load(self, load_n, now_ns):
        """sensors/load: the wheel load (N)."""
        if not (math.isfinite(load_n) and 0.0 <= load_n <= self.values['max_load_n']):
            self._reject('load_out_of_range', f'load {load_n:g} N outside [0, max_load_n]')
            return []
        self.load_n = float(load_n)
        self._load_ns = now_ns
        return []

    def load_stale(self, now_ns):
        """True when no load arrived within ``load_timeout_s`` (the last one is used)."""
        return self._load_ns is None or now_ns - self._load_ns > self.max_age_ns('load')

    def pressure(self, pressure_kpa, now_ns):
        """sensors/tyre_pressure (kPa): the current pressure (and the hold before any soil
        estimate)."""
        if not 0.0 < pressure_kpa < 2000.0:
            self._reject('pressure_out_of_range', f'tyre pressure {pressure_kpa:g} kPa')
            return []
        self.pressure_kpa = float(pressure_kpa)
        self._pressure_ns = now_ns
        if self.limiter is None:
            self.limiter = RateLimiter(self.pressure_kpa,
                                       self.values['pressure_rate_kpa_per_s'])
        return []

    def bekker_k(self, k, sigma, valid, now_ns):
        """estimate/bekker_k: k (N/m^(n+2)), its std, validity."""
        if not valid:
            self._reject('bekker_k_flagged_invalid', 'Bekker k flagged invalid by its producer')
        elif not 0.0 < k <= 1e10:
            self._reject('bekker_k_out_of_range', f'Bekker k = {k:g} outside (0, 1e10]')
        else:
            self.bekker['k'] = (float(k), float(sigma), True)
            self._soil_ns = now_ns
        return []

    def bekker_n(self, n, sigma, identified, now_ns):
        """estimate/bekker_n: n, its std, identified (else the nominal n; used either way)."""
        if not 0.0 < n <= 3.0:
            self._reject('bekker_n_out_of_range', f'Bekker n = {n:g} outside (0, 3]')
        else:
            self.bekker['n'] = (float(n), float(sigma), bool(identified))
            self._soil_ns = now_ns
        return []

    def sinkage(self, sinkage_m):
        """estimate/sinkage (m): compared with the sinkage the soil estimate predicts."""
        self.sinkage_m = float(sinkage_m)
        return []

    @property
    def soil(self):
        """The Soil of the Bekker estimate, or None before both k and n arrived."""
        if self.bekker['k'] is None or self.bekker['n'] is None:
            return None
        return bekker_soil(self.bekker['k'][0], self.bekker['n'][0], self.template)

    # -- the decision ---------------------------------------------------------------------
    def decision_speed_kmh(self, now_ns):
        """The speed the limits are applied at (km/h): measured + margin, or the fastest
        setting when the speed is missing or stale."""
        table = self.model.limits.speed_table
        if self.speed_stale(now_ns):
            return table.max_speed_kmh
        return min(self.speed_mps * KMH + self.values['speed_margin_kmh'], table.max_speed_kmh)

    def decide(self, now_ns, clock=None):
        """One decision at ``now_ns``; returns the actions (an Output once the tyre pressure
        is known). ``clock``: optional callable returning seconds, to time the decision."""
        if self.limiter is None:
            return []
        dt = 0.0 if self._decided_ns is None else max(now_ns - self._decided_ns, 0) / NS
        self._decided_ns = now_ns
        t0 = clock() if clock else 0.0
        v_kmh = self.decision_speed_kmh(now_ns)
        soil = self.soil
        actions = []
        try:
            lo, lo_name, hi, _ = admissible_interval(self.model, self.load_n, v_kmh)
            if soil is None:
                target = min(max(self.pressure_kpa, lo), hi)
                decision = None
                binding = lo_name if target > self.pressure_kpa else 'no_estimate'
            else:
                decision = optimise(soil, self.load_n, v_kmh, self.pressure_kpa, self.model)
                target = decision.optimal_pressure_kpa
                binding = decision.binding_constraint
        except ParameterError as exc:
            if self.binding != 'held':
                actions.append(Event('warning', f'decision failed, setpoint held at '
                                                f'{self.limiter.value:.1f} kPa: {exc}'))
            self._reject('decision_failed', str(exc))
            self.binding = 'held'
            self.decision = None
            return actions + [self._output(now_ns, False)]
        if decision is None:
            self.limiter.value = target               # the hold follows the tyre
        setpoint = self.limiter.update(target, dt)
        if not lo <= setpoint <= hi:                  # a limit applies at once: never below
            self.limiter.value = setpoint = min(max(setpoint, lo), hi)   # p_min(v)
        if binding != self.binding:
            actions.append(Event('info', f'binding constraint {self.binding} -> {binding} '
                                         f'(target {target:.1f} kPa at {v_kmh:.1f} km/h)'))
        self.binding, self.decision, self.target_kpa = binding, decision, target
        self.bounds = (lo, hi)
        self.decisions += 1
        if clock:
            self.decision_s_max = max(self.decision_s_max, clock() - t0)
        return actions + [self._output(now_ns, abs(setpoint - target) > 1e-9)]

    def _output(self, now_ns, rate_limited):
        d = self.decision
        nan = math.nan
        table = self.model.limits.speed_table
        tolerance = self.values['advisory_tolerance_kpa']
        v_safe = table.max_safe_speed_kmh(self.pressure_kpa + tolerance,
                                          max(self.load_n, 1.0))[0] / KMH
        predicted = nan
        if d is not None:
            predicted = float(self.model.curve(self.soil, self.load_n,
                                               [self.pressure_kpa])['sinkage_m'][0])
        lo, hi = self.bounds

        def of(name):
            return getattr(d, name) if d is not None else nan
        pred = {'setpoint': self.limiter.value * 1e3, 'target': self.target_kpa * 1e3,
                'measured_pressure': self.pressure_kpa * 1e3, 'lower_bound': lo * 1e3,
                'upper_bound': hi * 1e3, 'resistance_current': of('resistance_current_n'),
                'resistance_target': of('resistance_optimal_n'), 'saving': of('saving_n'),
                'saving_fraction': of('saving_fraction'),
                'compaction_target': of('compaction_optimal_n'),
                'flexing_target': of('flexing_optimal_n'),
                'sinkage_target': of('sinkage_optimal_m'),
                'sinkage_predicted_current': predicted, 'sinkage_estimated': self.sinkage_m,
                'max_safe_speed': v_safe, 'decision_speed': self.decision_speed_kmh(now_ns) / KMH,
                'soil_estimated': float(d is not None), 'rate_limited': float(rate_limited)}
        out = Output(int(now_ns), self.values['frame_id'], float(self.limiter.value),
                     self.binding, {k: float(x) for k, x in pred.items()}, float(v_safe))
        self.last_output = out
        return out

    # -- diagnostics ----------------------------------------------------------------------
    def status(self, now_ns, parameter_rejections=0, last_parameter_rejection=''):
        """The :class:`~tyre_soil_ros.loop.controller.Status` at ``now_ns``."""
        problems = []
        if self.limiter is None:
            problems.append('no tyre pressure measured yet: no command')
        if self.speed_stale(now_ns):
            problems.append('speed missing or stale: limits applied at the fastest setting')
        if self.load_stale(now_ns):
            problems.append(f'load stale or missing: deciding with {self.load_n:.0f} N')
        if self.soil is None:
            problems.append('no soil estimate yet: holding the measured pressure')
        elif now_ns - self._soil_ns > self.values['soil_timeout_s'] * NS:
            problems.append('soil estimate stale (still used)')
        if self.binding == 'held':
            problems.append('decision failed: last setpoint held')
        out, d = self.last_output, self.decision
        pred = out.prediction if out else {}
        k, n = self.bekker['k'], self.bekker['n']
        values = {
            'setpoint_kpa': self.limiter.value if self.limiter else None,
            'target_kpa': self.target_kpa, 'measured_pressure_kpa': self.pressure_kpa,
            'binding_constraint': self.binding,
            'lower_bound_kpa': self.bounds[0], 'upper_bound_kpa': self.bounds[1],
            'resistance_current_n': d.resistance_current_n if d else None,
            'resistance_target_n': d.resistance_optimal_n if d else None,
            'saving_n': d.saving_n if d else None,
            'saving_fraction': d.saving_fraction if d else None,
            'interior_optimum': d.interior if d else None,
            'stiffness_extrapolated': d.stiffness_extrapolated if d else None,
            'sinkage_target_m': d.sinkage_optimal_m if d else None,
            'sinkage_predicted_current_m': pred.get('sinkage_predicted_current'),
            'sinkage_estimated_m': self.sinkage_m,
            'max_safe_speed_kmh': pred.get('max_safe_speed', math.nan) * KMH,
            'speed_mps': self.speed_mps, 'decision_speed_kmh': self.decision_speed_kmh(now_ns),
            'standstill': self.standstill(now_ns), 'load_n': self.load_n,
            'bekker_k': k[0] if k else None, 'bekker_k_sigma': k[1] if k else None,
            'bekker_n': n[0] if n else None, 'bekker_n_sigma': n[1] if n else None,
            'bekker_n_identified': n[2] if n else None,
            'decisions': self.decisions, 'decision_ms_max': self.decision_s_max * 1e3,
            'limit_tightenings': self.tightenings, 'limit_loosenings': self.loosenings,
            'last_limit_tightening': self.last_tightening,
            'last_limit_loosening': self.last_loosening,
            'parameter_rejections': parameter_rejections,
            'last_parameter_rejection': last_parameter_rejection,
            'last_rejection': self.last_rejection,
        }
        for reason, count in self.rejections.items():
            values[f'rejected_{reason}'] = count
        level = 'warn' if problems else 'ok'
        return Status(level, '; '.join(problems) if problems else
                      f'optimal pressure, binding {self.binding}', values)
