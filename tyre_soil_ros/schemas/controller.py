"""Parameter schema of the controller node and the controller configuration it builds."""

from ..core.params import TYRES
from ..core.pid import (ANTI_WINDUP, ControllerConfig, ERROR_MODES, PidConfig,
                        PressureMapping)
from ..core.plant import Ctis
from ..core.tuning import CONTROLLED_ACTUATIONS, DEFAULT_GAINS
from .common import (check_ctis_range, DEAF_EXIT_PARAM, EXECUTOR_PARAM,
                     REALTIME_PRIORITY_PARAM)
from .param import Param

# Default gains: `tyre-soil tune --soil dry_sand_lll --plant paper --actuation force`
# (doc/controller.md gives the run and its margins).
SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    DEAF_EXIT_PARAM,
    # -- PID -----------------------------------------------------------------------------
    Param('kp', DEFAULT_GAINS['force'][0], 'Proportional gain', 'N/m', 0.0, 1e9),
    Param('ki', DEFAULT_GAINS['force'][1], 'Integral gain', 'N/(m s)', 0.0, 1e10),
    Param('kd', DEFAULT_GAINS['force'][2], 'Derivative gain (on the measurement)', 'N s/m',
          0.0, 1e8),
    Param('derivative_filter_s', 0.002, 'Time constant of the first-order derivative filter',
          's', 0.0, 10.0),
    Param('anti_windup', 'back_calculation', 'Anti-windup method', choices=ANTI_WINDUP),
    Param('tracking_time_s', 0.05, 'Back-calculation tracking time constant', 's', 1e-4,
          100.0),
    Param('force_min_n', -50000.0, 'Lower limit of the actuator force', 'N', -1e6, 0.0),
    Param('force_max_n', 50000.0, 'Upper limit of the actuator force', 'N', 0.0, 1e6),
    Param('force_rate_limit_n_per_s', 1.0e6, 'Largest change of the force per second', 'N/s',
          1.0, 1e9),
    Param('feedforward_n', 0.0, 'Constant feed-forward force added before the limits', 'N',
          -1e6, 1e6),
    Param('automatic', True, 'true: PID in the loop; false: manual force manual_force_n '
          '(bumpless both ways)'),
    Param('manual_force_n', 0.0, 'Force in manual mode', 'N', -1e6, 1e6),
    # -- error convention ----------------------------------------------------------------
    Param('mode', 'deflection', 'Error: deflection (e = deflection - sinkage, the paper) or '
          'target (e = target_sinkage_m - sinkage)', choices=ERROR_MODES),
    Param('target_sinkage_m', 0.08, 'Sinkage setpoint of the target mode', 'm', 0.0, 2.0),
    Param('actuation', 'force', 'Which command the plant obeys: force (output limits as '
          'set) or pressure (output limits tightened to the CTIS range; bumpless resume '
          'from the held pressure)', choices=CONTROLLED_ACTUATIONS),
    # -- pressure mapping ----------------------------------------------------------------
    Param('tyre', 'feda', 'Tyre data set of the pressure mapping', choices=tuple(TYRES),
          read_only=True),
    Param('nominal_pressure_kpa', 276.0, 'Pressure p0 the force is relative to (and the '
          'pressure held before any valid estimate)', 'kPa', 60.0, 700.0),
    Param('ctis_min_kpa', 100.0, 'Lowest pressure setpoint', 'kPa', 60.0, 700.0),
    Param('ctis_max_kpa', 700.0, 'Highest pressure setpoint', 'kPa', 60.0, 700.0),
    Param('pressure_rate_kpa_per_s', 10.0, 'Largest change of the pressure setpoint per '
          'second', 'kPa/s', 0.01, 1e4),
    Param('nominal_load_n', 16929.0, 'Load used by the mapping until sensors/load arrives',
          'N', 0.0, 1e6),
    # -- safety --------------------------------------------------------------------------
    Param('estimate_timeout_s', 0.2, 'No valid estimate answered for this long (node clock, '
          'from its arrival): stale, safe state; the estimator flags its own estimates invalid '
          'when its sensors fall silent', 's', 1e-3, 60.0),
    Param('max_estimate_age_s', 0.0, 'Estimates stamped older than this (against the node '
          'clock) are refused (stale_stamp); 0: by actuation, force 0.1 s (inside the shipped '
          "gains' 163-168 ms delay margin, leaving 60 ms for the command's way back), "
          "pressure 0.6 s (the estimator's 0.5 s history of lagged measurements, inside the "
          '0.70 s delay margin of the CTIS loop)',
          's', 0.0, 60.0),
    Param('watchdog_period_s', 0.05, 'Period of the staleness check (node clock)', 's', 1e-3,
          10.0, read_only=True),
    Param('latency_warn_s', 0.04, 'With force actuation, /diagnostics warns when an answered '
          'estimate was older than this (measurement to command; the shipped force gains '
          'turn unstable beyond 168 ms of loop latency on loose sand, 53 ms with the '
          "paper's undamped sub-soil)", 's', 1e-3, 60.0),
    Param('stamp_tolerance_s', 0.0005, 'Sinkage and deflection stamps closer than this '
          'are a pair', 's', 0.0, 1.0),
    Param('max_sinkage_m', 1.0, 'Estimates with |value| above this are out of range', 'm',
          1e-3, 10.0),
    Param('max_load_n', 1.0e6, 'Loads (and measured |actuator forces|) above this are out '
          'of range', 'N', 1.0, 1e7),
    Param('load_timeout_s', 1.0, 'Older loads are reported stale (the last one is used); '
          'older measured actuator forces are refused and end the actuator check', 's',
          1e-3, 60.0),
    Param('actuator_check', True, 'With force actuation, compare sensors/actuator_force '
          'with the commands and, while the plant does not follow them, confine the force '
          'to the applied force +- actuator_tolerance_n / 2'),
    Param('actuator_tolerance_n', 2000.0, 'A measured actuator force further than this from '
          'every command of the window means the plant is not following', 'N', 1.0, 1e6),
    Param('actuator_window_s', 0.1, 'Longest delay from publishing a force command to its '
          'effect in sensors/actuator_force (transport, plant step, actuator lag)', 's',
          1e-3, 10.0),
    Param('frame_id', 'wheel', 'header.frame_id of the commands when no estimate gave one',
          read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]


#: The age bound of ``max_estimate_age_s: 0`` per actuation (s). Force: below the 163 ms (dense
#: sand) and 168 ms (loose sand) delay margin of the shipped force gains on the default plant
#: (doc/controller.md, "Loop latency"): an older estimate would be answered where that loop is
#: unstable. Pressure: the estimator's ``history_length_s`` (0.5 s: it re-runs measurements
#: lagged that much and stays valid) plus 0.1 s for its own processing and the estimate's
#: transport (0.50-0.52 s old at 0.5 s of sensor latency, test_lagged_inputs.py), inside the
#: 0.70 s delay margin of the pressure loop with the shipped gains on loose sand (unbounded
#: up to 2 s on dense sand; ``core.tuning.delay_margin(..., 'pressure', max_delay_s=2,
#: duration_s=60, dt=0.005)``, 10 ms resolution).
AUTO_MAX_ESTIMATE_AGE_S = {'force': 0.1, 'pressure': 0.6}


def max_estimate_age_s(v):
    """The oldest estimate (s, stamp against the node clock) answered with values ``v``."""
    return v['max_estimate_age_s'] or AUTO_MAX_ESTIMATE_AGE_S[v['actuation']]


def build_config(v):
    """ControllerConfig from parameter values (raises ParameterError on bad combinations)."""
    check_ctis_range(v)
    pid = PidConfig(kp=v['kp'], ki=v['ki'], kd=v['kd'],
                    derivative_filter_s=v['derivative_filter_s'],
                    output_min=v['force_min_n'], output_max=v['force_max_n'],
                    rate_limit=v['force_rate_limit_n_per_s'], anti_windup=v['anti_windup'],
                    tracking_time_s=v['tracking_time_s'])
    ctis = Ctis(pressure_min_kpa=v['ctis_min_kpa'], pressure_max_kpa=v['ctis_max_kpa'],
                max_rate_kpa_per_s=v['pressure_rate_kpa_per_s'])
    mapping = PressureMapping(tyre=TYRES[v['tyre']], ctis=ctis,
                              nominal_pressure_kpa=v['nominal_pressure_kpa'])
    return ControllerConfig(pid=pid, mode=v['mode'], target_sinkage_m=v['target_sinkage_m'],
                            actuation=v['actuation'], mapping=mapping,
                            pressure_rate_kpa_per_s=v['pressure_rate_kpa_per_s'])
