"""Parameter schema of the estimator node and the filter configuration it builds from them."""

from dataclasses import fields, replace

from ..core.bekker_online import BekkerOnline, SteadyRule
from ..core.errors import ProfileError
from ..core.estimator import EstimatorConfig, Gating, Noise
from ..core.params import TYRES
from ..core.profiles import NODE_SOIL
from ..core.soil_fit import SoilFitConfig
from ..core.soil import IdentificationOptions, SUBSOIL_DAMPINGS
from .common import (DEAF_EXIT_PARAM, EXECUTOR_PARAM, REALTIME_PRIORITY_PARAM, SOIL_DAMPING_PARAM,
                     SUBSOIL_FRACTION_PARAM)
from .param import Param

#: Where the actuator force that drives the prediction comes from (parameter force_input).
FORCE_INPUTS = ('measured', 'command', 'none')

# One source per default: the filter's settings default to the core dataclasses' defaults.
_NOISE, _GATING = Noise(), Gating()
_CONFIG = {f.name: f.default for f in fields(EstimatorConfig)}

SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    DEAF_EXIT_PARAM,
    Param('sensor_queue_depth', 5, 'Samples each sensor subscription keeps (best effort, '
          'keep last): a stall of depth / rate loses none. 5 is rclpy\'s sensor-data depth '
          '(25 ms at 200 Hz); 20 for 1 kHz sensors (a 20 ms stall), at the price of up to '
          'depth / rate of backlog taken late when the node is starved', '', 1, 1000,
          read_only=True),
    # -- priors and structure -------------------------------------------------------------
    Param('nominal_profile', NODE_SOIL, 'Soil profile whose identification gives '
          'the priors Ms, Mss (ratio), Cs, the compliance split and the initial stiffness; '
          'changing it re-initialises the filter'),
    Param('soil_profile_file', '', 'Extra soil-profile library file (merged over the shipped '
          'one)', read_only=True),
    Param('tyre', 'feda', 'Tyre model (Kt, Ct from the measured pressure)',
          choices=tuple(TYRES), read_only=True),
    Param('nominal_load_n', _CONFIG['nominal_load_n'], 'Load at which the priors are '
          'identified', 'N', 1.0, 1e6, read_only=True),
    Param('nominal_pressure_kpa', _CONFIG['pressure_kpa'], 'Tyre pressure assumed until '
          'sensors/tyre_pressure reports', 'kPa', 60.0, 700.0, read_only=True),
    replace(SUBSOIL_FRACTION_PARAM, read_only=True,
            description=SUBSOIL_FRACTION_PARAM.description + '; not identifiable from the '
            'measurements'),
    replace(SOIL_DAMPING_PARAM, read_only=True),
    Param('subsoil_damping', IdentificationOptions().subsoil_damping, 'Sub-soil damping Css of '
          'the filter\'s model: none (Css = 0, the paper\'s) or lysmer (the radiation damping '
          'of the patch); the plant\'s, so the filter models the same Css',
          choices=SUBSOIL_DAMPINGS, read_only=True),
    # -- measurement and process noise (runtime) ------------------------------------------
    Param('wheel_noise_m', _NOISE.wheel_position_m, 'Std of the wheel displacement '
          'measurement', 'm', 1e-7, 1.0),
    Param('wheel_velocity_noise_mps', _NOISE.wheel_velocity_mps, 'Std of the wheel velocity '
          'measurement', 'm/s', 1e-7, 1.0),
    Param('deflection_noise_m', _NOISE.deflection_m, 'Std of the tyre deflection measurement',
          'm', 1e-7, 1.0),
    Param('deflection_velocity_noise_mps', _NOISE.deflection_rate_mps, 'Std of the deflection '
          'rate measurement', 'm/s', 1e-7, 1.0),
    Param('load_noise_n', _NOISE.load_noise_n, 'Std of the load measurement (enters as process '
          'noise)', 'N', 0.0, 1e5),
    Param('accel_noise', _NOISE.accel_noise, 'White acceleration noise density on wheel and '
          'soil masses (model mismatch)', 'm/s^2/sqrt(Hz)', 0.0, 1e3),
    Param('subsoil_accel_noise', _NOISE.subsoil_accel_noise, 'White acceleration noise density '
          'on the sub-soil mass', 'm/s^2/sqrt(Hz)', 0.0, 1e3),
    Param('stiffness_walk', _NOISE.stiffness_walk, 'Random-walk density of ln K_soil',
          '1/sqrt(s)', 0.0, 10.0),
    Param('mass_walk', _NOISE.mass_walk, 'Random-walk density of the log soil-mass scale',
          '1/sqrt(s)', 0.0, 10.0),
    # -- gating and health (runtime) ------------------------------------------------------
    Param('gate_chi2', _GATING.gate_chi2, 'Outlier gate: maximum NIS of a 2-D update '
          '(chi-square, 2 dof)', '', 1.0, 1e6),
    Param('max_consecutive_rejections', _GATING.max_consecutive_rejections, 'Gated updates in '
          'a row of one sensor that mean a model change (covariance re-opened)', '', 1, 100000),
    Param('nis_window', _GATING.nis_window, 'Updates per NIS consistency window', '', 10,
          1000000),
    Param('nis_alpha', _GATING.nis_alpha, 'Two-sided significance of the NIS window bounds', '',
          1e-9, 0.5),
    Param('divergence_windows', _GATING.divergence_windows, 'NIS windows in a row above the '
          'bound that mean divergence (re-initialise)', '', 1, 10000),
    # -- prior (runtime; applied at the next re-initialisation) ---------------------------
    Param('initial_stiffness_n_per_m', _CONFIG['initial_stiffness_n_per_m'], 'Initial K_soil '
          '(0: the nominal profile\'s)', 'N/m', 0.0, 1e10),
    Param('initial_log_stiffness_sigma', _CONFIG['initial_log_stiffness_sigma'], 'Initial std '
          'of ln K_soil', '', 1e-3, 10.0),
    Param('initial_log_mass_sigma', _CONFIG['initial_log_mass_sigma'], 'Initial std of the log '
          'soil-mass scale', '', 1e-3, 10.0),
    # -- inputs and timing (runtime) ------------------------------------------------------
    Param('force_input', 'measured', 'The actuator force the prediction applies: measured '
          '(sensors/actuator_force), command (command/actuator_force, for a plant without a '
          'force sensor) or none (0)', choices=FORCE_INPUTS),
    Param('force_timeout_s', 0.5, 'An actuator force (measured or commanded) older than this '
          'is taken as 0 (the simulator\'s command watchdog)', 's', 0.001, 60.0),
    Param('actuator_force_noise_n', _NOISE.force_noise_n, 'Std of the actuator force input '
          '(enters as process noise; the measured force\'s noise)', 'N', 0.0, 1e5),
    Param('sensor_timeout_s', 0.1, 'A sensor silent longer is reported silent; both position '
          'sensors silent: predict-only', 's', 0.001, 60.0),
    Param('invalid_after_s', 0.5, 'Estimates are flagged invalid after this much silence of '
          'the position sensors', 's', 0.001, 600.0),
    Param('max_stamp_age_s', 1.0, 'Messages stamped older than this (against the node clock) '
          'are rejected', 's', 0.001, 3600.0),
    Param('max_future_s', 0.05, 'Messages stamped further ahead of the node clock are '
          'rejected', 's', 0.0, 10.0),
    Param('publish_rate_hz', 200.0, 'Rate of the estimate topics: the estimates of a stamp '
          'go out once it is at least 1/rate (less half a measurement period) after the last '
          'published stamp; every measurement still updates the filter (0: every stamp). '
          'Default: the loop\'s 200 Hz (1 kHz sensors: five publications per 5 ms, not per '
          '1 ms; the newest estimate out is then up to 4 ms older, a published one no later)',
          'Hz', 0.0, 10000.0),
    Param('history_length_s', 0.5, 'A position measurement stamped up to this much before the '
          'newest one re-runs the filter from its stamp (a lagging link, sensors with '
          'different latencies); an older one is rejected (0: no re-runs)', 's', 0.0, 5.0),
    Param('lift_off_gap_m', 0.002, 'The wheel is taken as airborne (estimates flagged invalid, '
          'the filter held, re-seeded at touch-down) while the measured deflection plus '
          'actuator force / Kt(p) is a gap (negative) of more than this, under at least a '
          'tenth of nominal_load_n (default: 4 sigma of the 0.5 mm sensor); 0: never', 'm',
          0.0, 1.0),
    Param('touch_down_settle_s', 0.3, 'After a touch-down the stiffness and mass scale are held '
          'and the stiffness flagged invalid this long (the landing transient is not a soil '
          'change)', 's', 0.0, 60.0),
    Param('bekker_sample_period_s', 0.05, 'At most one steady-sinkage sample of the Bekker '
          'fit (estimate/bekker_k, bekker_n) per this period', 's', 0.001, 60.0,
          read_only=True),
    Param('bekker_max_sinkage_rate_mps', 0.005, 'A sample is steady only while the estimated '
          'sinkage rate is at most this', 'm/s', 1e-6, 10.0, read_only=True),
    Param('bekker_min_samples', 20, 'Samples before estimate/bekker_k is flagged valid', '', 1,
          1000000, read_only=True),
    Param('bekker_min_pressure_span_kpa', SoilFitConfig().min_pressure_span_kpa, 'Span of the '
          'sampled tyre pressures from which n may be identified (before: the nominal '
          'profile\'s n, flagged)', 'kPa', 0.0, 1000.0, read_only=True),
    Param('pressure_time_constant_s', _CONFIG['pressure_input_lag_s'], 'Low-pass time '
          'constant of the measured tyre pressure (Kt, Ct follow it; the filter inverts the '
          'lag of its default)', 's', 0.0, 100.0),
    Param('valid_stiffness_rel_sigma', 0.2, 'The stiffness estimate is flagged invalid while '
          'its relative std is above this (sinkage and deflection do not wait for it)', '',
          1e-4, 100.0),
    Param('frame_id', 'wheel', 'header.frame_id of the published estimates', read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]

NOISE_KEYS = {'wheel_noise_m': 'wheel_position_m', 'wheel_velocity_noise_mps':
              'wheel_velocity_mps', 'deflection_noise_m': 'deflection_m',
              'deflection_velocity_noise_mps': 'deflection_rate_mps',
              'load_noise_n': 'load_noise_n', 'actuator_force_noise_n': 'force_noise_n',
              'accel_noise': 'accel_noise',
              'subsoil_accel_noise': 'subsoil_accel_noise', 'stiffness_walk': 'stiffness_walk',
              'mass_walk': 'mass_walk'}
GATING_KEYS = ('gate_chi2', 'max_consecutive_rejections', 'nis_window', 'nis_alpha',
               'divergence_windows')
PRIOR_KEYS = ('initial_stiffness_n_per_m', 'initial_log_stiffness_sigma',
              'initial_log_mass_sigma')
POSITION_SENSORS = {'wheel': ['wheel'], 'deflection': ['tyre_deflection']}
#: Input topics by their counter prefix on /diagnostics (force: the command).
INPUT_TOPICS = ('wheel', 'deflection', 'load', 'pressure', 'actuator_force', 'force')


def build_noise(v):
    """core Noise from parameter values."""
    return Noise(**{field: float(v[key]) for key, field in NOISE_KEYS.items()})


def build_gating(v):
    """core Gating from parameter values."""
    return Gating(**{key: v[key] for key in GATING_KEYS})


def build_bekker(v, library):
    """core BekkerOnline (the steady-sinkage Bekker fit) from parameter values."""
    rule = SteadyRule(period_s=v['bekker_sample_period_s'],
                      max_sinkage_rate_mps=v['bekker_max_sinkage_rate_mps'],
                      min_samples=v['bekker_min_samples'])
    return BekkerOnline(library[v['nominal_profile']], TYRES[v['tyre']], rule,
                        SoilFitConfig(min_pressure_span_kpa=v['bekker_min_pressure_span_kpa']))


def build_config(v, library):
    """core EstimatorConfig from parameter values (raises ParameterError/ProfileError)."""
    name = v['nominal_profile']
    if name not in library:
        raise ProfileError(f'nominal_profile = {name!r} is not a known soil profile; known: '
                           + ', '.join(sorted(library)))
    options = IdentificationOptions(
        subsoil_compliance_fraction=v['subsoil_compliance_fraction'],
        damping_pa_s_per_m=v['soil_damping_pa_s_per_m'], subsoil_damping=v['subsoil_damping'])
    return EstimatorConfig(
        soil=library[name], tyre=TYRES[v['tyre']], nominal_load_n=v['nominal_load_n'],
        pressure_kpa=v['nominal_pressure_kpa'], options=options, noise=build_noise(v),
        gating=build_gating(v), pressure_input_lag_s=float(v['pressure_time_constant_s']),
        **{key: float(v[key]) for key in PRIOR_KEYS})
