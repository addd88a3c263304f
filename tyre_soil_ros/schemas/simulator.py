"""Parameter schema of the simulator node and the plant, load and library it builds from them."""

import array
import os

from ..core.errors import ParameterError, ProfileError
from ..core.params import TYRES
from ..core.plant import ACTUATIONS, CONTACTS, Ctis, PlantConfig, PLANTS
from ..core.profiles import NODE_SOIL, default_profile_file, load_library
from ..core.simulation import LoadScenario, SCENARIOS, SPEED_SCENARIOS, SpeedScenario
from ..core.soil import IdentificationOptions, STIFFNESS_KINDS
from .common import (check_ctis_range, DEAF_EXIT_PARAM, EXECUTOR_PARAM, REALTIME_PRIORITY_PARAM,
                     SOIL_DAMPING_PARAM, SUBSOIL_DAMPING_PARAM, SUBSOIL_FRACTION_PARAM)
from .param import Param, STRING_ARRAY

#: The parameter schema of the node (``doc/simulator.md`` renders it with markdown_table).
SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    DEAF_EXIT_PARAM,
    # -- time ---------------------------------------------------------------------------
    Param('internal_step_s', 0.001, 'Fixed internal integration step of the plant', 's',
          1e-5, 0.01, read_only=True),
    Param('update_period_s', 0.005, 'Period of the wall-clock timer that advances the '
          'simulation (steps are done in batches; 0.001 for smooth 1 kHz streams)', 's', 1e-4,
          0.1, read_only=True),
    Param('publish_lead_s', 0.002, 'Wall time the plant is stepped ahead of the clock at '
          'each timer tick, the timer locked that much before a wheel sample falls due: the '
          'steps are computed before their samples fall due and each sample is published at '
          'its stamp (the node waits for it; never before). Applies to a timer locked on the '
          "wheel stream's phase (a timer period of whole steps sharing more than one step "
          'with the wheel period) without publish_clock, at most half update_period_s; 0: a '
          'sample goes out at the first tick after it falls due', 's', 0.0, 0.05),
    Param('real_time_factor', 1.0, 'Simulated seconds per wall second (1.0 = wall clock; '
          'larger runs faster when the machine can)', '', 0.01, 1000.0),
    Param('publish_clock', False, 'Publish /clock with the simulated time and stamp every '
          'message with it', read_only=True),
    Param('paused', False, 'Stop advancing the simulation (the timer does nothing)'),
    Param('frame_id', 'wheel', 'header.frame_id of every published message', read_only=True),
    # -- plant --------------------------------------------------------------------------
    Param('plant', 'paper', 'Plant model: paper (constant soil elements) or pressure '
          '(contact-patch soil, pressure-dependent tyre)', choices=PLANTS, read_only=True),
    Param('tyre', 'feda', 'Tyre data set', choices=tuple(TYRES), read_only=True),
    Param('soil_profile', NODE_SOIL, 'Soil profile name in the library; a runtime '
          'change is a terrain change (state continuous, elements switch)'),
    Param('soil_profile_file', '', 'Optional extra soil library file (YAML) merged over the '
          'shipped one (empty: shipped library only)'),
    Param('nominal_pressure_kpa', 276.0, 'Tyre pressure at start and the pressure the soil '
          'elements are identified at; with actuation none/force a change re-inflates the '
          'tyre at once', 'kPa', 60.0, 700.0),
    Param('nominal_load_n', 16929.0, 'Wheel load the soil elements are identified at',
          'N', 1.0, 1e6),
    SOIL_DAMPING_PARAM,
    SUBSOIL_DAMPING_PARAM,
    SUBSOIL_FRACTION_PARAM,
    Param('contact', PlantConfig.contact, 'Tyre-soil contact: unilateral (the tyre cannot '
          'pull the soil: the wheel lifts off and lands, ground_truth/contact) or bilateral '
          '(the linear model)', choices=CONTACTS, read_only=True),
    Param('soil_stiffness_kind', 'secant', 'Soil stiffness from Bekker: secant (W/z0) or '
          'tangent (n W/z0)', choices=STIFFNESS_KINDS),
    Param('ctis_min_kpa', 100.0, 'CTIS minimum pressure', 'kPa', 60.0, 700.0),
    Param('ctis_max_kpa', 700.0, 'CTIS maximum pressure', 'kPa', 60.0, 700.0),
    Param('ctis_time_constant_s', 5.0, 'CTIS first-order lag time constant', 's', 0.01,
          1000.0),
    Param('ctis_max_rate_kpa_per_s', 10.0, 'CTIS maximum inflation/deflation rate',
          'kPa/s', 0.01, 1e4),
    Param('terrain_sequence', STRING_ARRAY, 'Scripted terrain changes, a '
          'list of "TIME_S:PROFILE" strings in simulated time (entries already past when set '
          'at runtime are skipped)'),
    # -- actuation ------------------------------------------------------------------------
    Param('actuation', 'none', 'Which command drives the plant', choices=ACTUATIONS),
    Param('max_actuator_force_n', 50000.0, 'Largest accepted |actuator force| command', 'N',
          0.0, 1e6),
    Param('command_timeout_s', 0.5, 'Watchdog: a command older than this is dropped (force '
          '-> 0, pressure held) and commands stamped older are rejected', 's', 0.001, 60.0),
    Param('command_future_tolerance_s', 0.05, 'Commands stamped further ahead of the '
          "simulator's time are rejected", 's', 0.0, 10.0),
    # -- load scenario --------------------------------------------------------------------
    Param('load_scenario', 'step', 'Wheel load F(t): constant, step, ramp or rough',
          choices=SCENARIOS),
    Param('load_n', 16929.0, 'Load (after the step / end of the ramp / mean of rough)', 'N',
          0.0, 1e6),
    Param('load_initial_n', 0.0, 'Load before the step / start of the ramp', 'N', 0.0, 1e6),
    Param('load_start_time_s', 0.5, 'Simulated time of the step / ramp start', 's', 0.0,
          1e6),
    Param('load_ramp_time_s', 1.0, 'Duration of the ramp', 's', 1e-3, 1e6),
    Param('roughness_rms_n', 500.0, 'RMS of the road-roughness load (rough)', 'N', 0.0, 1e5),
    Param('roughness_components', 8, 'Number of roughness sinusoids (0.5-20 Hz)', '', 1, 256),
    Param('roughness_seed', 0, 'Seed of the roughness phases', '', 0, 2**31 - 1),
    # -- vehicle speed --------------------------------------------------------------------
    Param('speed_scenario', 'constant', "Vehicle speed v(t): constant (speed_mps), step "
          "(speed_initial_mps before speed_start_time_s, speed_mps after) or profile "
          "(speed_profile); published on sensors/speed; the pressure plant's patch lag is "
          'l / v, capped at patch_time_constant_s', choices=SPEED_SCENARIOS),
    Param('speed_mps', 0.0, 'Vehicle speed (after the step); 0 is a stationary wheel',
          'm/s', 0.0, 100.0),
    Param('speed_initial_mps', 0.0, 'Vehicle speed before the step', 'm/s', 0.0, 100.0),
    Param('speed_start_time_s', 0.0, 'Simulated time of the speed step', 's', 0.0, 1e6),
    Param('speed_profile', STRING_ARRAY, 'Drive of the profile scenario: "TIME_S:SPEED_MPS" '
          'points in simulated time, strictly increasing times, linear between them, the '
          'first and last speed held before and after'),
    Param('patch_time_constant_s', PlantConfig.patch_time_constant_s, "Patch lag of a "
          "stationary or slow wheel (pressure plant): the lag is min(l / v, this)", 's',
          1e-3, 100.0),
    # -- sensors --------------------------------------------------------------------------
    Param('noise_seed', 0, 'Seed of the sensor noise (one stream per sensor)', '', 0,
          2**31 - 1, read_only=True),
    Param('wheel_noise_m', 0.0005, 'Std of the wheel displacement noise', 'm', 0.0, 1.0),
    Param('wheel_velocity_noise_mps', 0.01, 'Std of the wheel velocity noise', 'm/s', 0.0,
          10.0),
    Param('deflection_noise_m', 0.0005, 'Std of the tyre deflection noise', 'm', 0.0, 1.0),
    Param('deflection_velocity_noise_mps', 0.01, 'Std of the deflection rate noise', 'm/s',
          0.0, 10.0),
    Param('load_noise_n', 50.0, 'Std of the wheel load noise', 'N', 0.0, 1e5),
    Param('actuator_force_noise_n', 50.0, 'Std of the measured actuator force '
          '(sensors/actuator_force, published with sensors/load at load_rate_hz)', 'N', 0.0,
          1e5),
    Param('pressure_noise_pa', 1000.0, 'Std of the tyre pressure noise', 'Pa', 0.0, 1e5),
    Param('wheel_rate_hz', 200.0, 'Rate of sensors/wheel (simulated time)', 'Hz', 0.1, 1e4),
    Param('deflection_rate_hz', 200.0, 'Rate of sensors/deflection', 'Hz', 0.1, 1e4),
    Param('load_rate_hz', 200.0, 'Rate of sensors/load and sensors/actuator_force', 'Hz',
          0.1, 1e4),
    Param('pressure_rate_hz', 100.0, 'Rate of sensors/tyre_pressure', 'Hz', 0.1, 1e4),
    Param('truth_rate_hz', 100.0, 'Rate of the ground_truth/* topics', 'Hz', 0.1, 1e4),
    Param('truth_log_file', '', 'CSV file the ground truth of every plant step is written to '
          '(for evaluation at the plant rate without DDS; written at each diagnostics period '
          'and at shutdown; empty: off)', read_only=True),
    Param('speed_rate_hz', 50.0, 'Rate of sensors/speed', 'Hz', 0.1, 1e4),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]

#: Rate parameters and the stream each one sets.
RATES = {'wheel_rate_hz': 'wheel', 'deflection_rate_hz': 'deflection',
         'load_rate_hz': 'load', 'pressure_rate_hz': 'pressure', 'truth_rate_hz': 'truth',
         'speed_rate_hz': 'speed'}

#: Parameters whose runtime change rebuilds the plant configuration (a terrain change).
PLANT_KEYS = ('soil_profile', 'soil_profile_file', 'nominal_pressure_kpa', 'nominal_load_n',
              'soil_damping_pa_s_per_m', 'subsoil_damping', 'subsoil_compliance_fraction',
              'soil_stiffness_kind', 'ctis_min_kpa', 'ctis_max_kpa', 'ctis_time_constant_s',
              'ctis_max_rate_kpa_per_s', 'patch_time_constant_s')
#: Parameters whose runtime change rebuilds the speed scenario.
SPEED_KEYS = ('speed_scenario', 'speed_mps', 'speed_initial_mps', 'speed_start_time_s',
              'speed_profile')
#: Parameters whose runtime change rebuilds the load scenario.
LOAD_KEYS = ('load_scenario', 'load_n', 'load_initial_n', 'load_start_time_s',
             'load_ramp_time_s', 'roughness_rms_n', 'roughness_components', 'roughness_seed')
#: Parameters whose runtime change reconfigures the command channels.
COMMAND_KEYS = ('max_actuator_force_n', 'command_timeout_s', 'command_future_tolerance_s',
                'ctis_min_kpa', 'ctis_max_kpa')


def library_for(values, cache):
    """Soil library for a profile-file value: the shipped one plus the optional file.

    Cached in ``cache`` (a dict) under the file's path and modification time, so a changed
    file is read again; an unreadable one is never cached (load_library raises naming it).
    """
    path = values['soil_profile_file']
    try:
        key = (path, os.stat(path).st_mtime_ns) if path else (path, None)
    except OSError:
        key = None
    if key is None or key not in cache:
        library = load_library([path] if path else ())
        cache.clear()
        cache[key] = library
    return cache[key]


def build_plant_config(values, library):
    """PlantConfig from parameter values; raises ParameterError/ProfileError with a reason."""
    name = values['soil_profile']
    if name not in library:
        where = values['soil_profile_file'] or default_profile_file()
        raise ProfileError(f'soil_profile: {where}: unknown soil profile {name!r}; known '
                           'profiles: ' + ', '.join(sorted(library)))
    check_ctis_range(values)
    ctis = Ctis(pressure_min_kpa=values['ctis_min_kpa'], pressure_max_kpa=values['ctis_max_kpa'],
                time_constant_s=values['ctis_time_constant_s'],
                max_rate_kpa_per_s=values['ctis_max_rate_kpa_per_s'])
    p = values['nominal_pressure_kpa']
    if not ctis.pressure_min_kpa <= p <= ctis.pressure_max_kpa:
        raise ParameterError(f'nominal_pressure_kpa = {p:g} is outside the CTIS range '
                             f'[ctis_min_kpa = {ctis.pressure_min_kpa:g}, ctis_max_kpa = '
                             f'{ctis.pressure_max_kpa:g}]')
    options = IdentificationOptions(
        subsoil_compliance_fraction=values['subsoil_compliance_fraction'],
        damping_pa_s_per_m=values['soil_damping_pa_s_per_m'],
        stiffness=values['soil_stiffness_kind'], subsoil_damping=values['subsoil_damping'])
    config = PlantConfig(soil=library[name], tyre=TYRES[values['tyre']], kind=values['plant'],
                         pressure_kpa=p, nominal_load_n=values['nominal_load_n'],
                         options=options, ctis=ctis, contact=values['contact'],
                         patch_time_constant_s=values['patch_time_constant_s'])
    config.nominal_elements()   # identification errors (e.g. a load beyond the tyre) now
    return config


def parse_speed_point(index, entry):
    """``"TIME_S:SPEED_MPS"`` -> (time s, speed m/s); errors name the entry."""
    where = f'speed_profile[{index}] = {entry!r}'
    if not isinstance(entry, str) or entry.count(':') != 1:
        raise ParameterError(f'{where}: expected "TIME_S:SPEED_MPS", e.g. "20.0:2.78"')
    try:
        return tuple(float(part) for part in entry.split(':'))
    except ValueError:
        raise ParameterError(f'{where}: expected two numbers "TIME_S:SPEED_MPS"') from None


def build_speed(values):
    """SpeedScenario from parameter values."""
    entries = values.get('speed_profile')
    if not isinstance(entries, (list, tuple, array.array)):
        entries = ()                    # unset (declared by type alone)
    points = tuple(parse_speed_point(i, e) for i, e in enumerate(entries))
    try:
        return SpeedScenario(kind=values['speed_scenario'], speed_mps=values['speed_mps'],
                             initial_speed_mps=values['speed_initial_mps'],
                             start_time_s=values['speed_start_time_s'], points=points)
    except ParameterError as exc:
        if 'points' not in str(exc):
            raise
        raise ParameterError(f'speed_profile {list(entries)!r}: {exc}') from None


def build_load(values):
    """LoadScenario from parameter values."""
    return LoadScenario(kind=values['load_scenario'], load_n=values['load_n'],
                        initial_load_n=values['load_initial_n'],
                        start_time_s=values['load_start_time_s'],
                        ramp_time_s=values['load_ramp_time_s'],
                        roughness_rms_n=values['roughness_rms_n'],
                        roughness_components=values['roughness_components'],
                        seed=values['roughness_seed'])
