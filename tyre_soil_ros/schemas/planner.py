"""Parameter schema of the planner node and the mobility model it builds from them.

The limits' defaults are the core's (``core/mobility.py``, where each is sourced or marked
[assumption]): the FEDA speed table (TM 9-2320-364-10 ratios, pressures at the reference load
16 929 N), a maximum deflection of 0.35 of the section height, no compaction limit, the CTIS
range 100-700 kPa. Which of them may change while the vehicle moves: doc/planner.md.
"""

from ..core.errors import ParameterError
from ..core.mobility import (check_reachable, FEDA_PRESETS, FlexingLoss, Limits,
                             MobilityModel, Preset, SpeedTable)
from ..core.plant import Ctis
from ..core.profiles import NODE_SOIL
from .common import check_ctis_range, EXECUTOR_PARAM, REALTIME_PRIORITY_PARAM
from .param import Param

_FLEX = FlexingLoss()

SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    # -- safety limits (tighten any time; loosen only at standstill) ----------------------
    Param('speed_table_names', [p.name for p in FEDA_PRESETS], 'CTIS settings of the '
          'speed table p_min(v), slowest first (safety limit)'),
    Param('speed_table_pressures_kpa', [p.pressure_kpa for p in FEDA_PRESETS],
          'Minimum pressure of each setting at the reference load 16929 N, strictly '
          'increasing; scaled with (F / 16929)^(1/0.657) (safety limit)', 'kPa'),
    Param('speed_table_max_speeds_kmh', [p.max_speed_kmh for p in FEDA_PRESETS],
          'Maximum speed of each setting, strictly increasing; above the last one no '
          'pressure is admissible (safety limit)', 'km/h'),
    Param('max_deflection_ratio', 0.35, 'Largest tyre deflection as a fraction of the '
          'section height 217.75 mm (safety limit)', '', 0.01, 1.0),
    Param('max_soil_stress_kpa', 0.0, 'Allowable SoilFlex peak soil stress; 0: no '
          'compaction limit (safety limit)', 'kPa', 0.0, 1e4),
    Param('ctis_min_kpa', 100.0, 'Lowest pressure setpoint (safety limit)', 'kPa', 60.0,
          700.0),
    Param('ctis_max_kpa', 700.0, 'Highest pressure setpoint (safety limit)', 'kPa', 60.0,
          700.0),
    Param('speed_margin_kmh', 5.0, 'The speed table is applied at the measured speed plus '
          'this, so the tyre re-inflates before a setting\'s maximum speed is reached '
          '(lowering it is a loosening)', 'km/h', 0.0, 100.0),
    Param('standstill_speed_mps', 0.1, 'Below this measured speed the vehicle stands still '
          'and limits may be loosened (raising it is a loosening)', 'm/s', 0.0, 1.0),
    Param('advisory_tolerance_kpa', 3.0, 'The speed advisory counts a measured pressure '
          'this far below a setting\'s pressure as that setting (the CTIS approaches its '
          'setpoint asymptotically; sensor noise; raising it is a loosening)', 'kPa', 0.0,
          50.0),
    # -- decision ------------------------------------------------------------------------
    Param('pressure_rate_kpa_per_s', 10.0, 'Largest change of the pressure setpoint per '
          'second towards the optimum (a rise to the lower limit is commanded at once)',
          'kPa/s', 0.01, 1e4),
    Param('flexing_coefficient', _FLEX.coefficient, 'Flexing-loss coefficient f0 at '
          '276 kPa (Schuring form; assumption)', '', 0.0, 1.0),
    Param('flexing_pressure_exponent', _FLEX.pressure_exponent, 'Exponent alpha of the '
          'flexing loss (p/p0)^alpha (Schuring: -0.4)', '', -3.0, 0.0),
    Param('strength_profile', NODE_SOIL, 'Soil profile whose cohesion and friction angle '
          'the traction report uses (the decision uses only the Bekker estimate); a name '
          'in the shipped library'),
    Param('nominal_load_n', 16929.0, 'Load used until sensors/load arrives (and where the '
          'limits are checked for reachability)', 'N', 1.0, 1e6),
    Param('decision_period_s', 0.1, 'Period of the decision and of command/tyre_pressure '
          '(node clock)', 's', 1e-3, 10.0, read_only=True),
    # -- inputs --------------------------------------------------------------------------
    Param('max_speed_mps', 60.0, 'Measured speeds above this are out of range (refused: the '
          'last good speed is kept; lowering it is a loosening)', 'm/s', 0.1, 1000.0),
    Param('speed_timeout_s', 0.5, 'An older speed is stale: the decision then assumes the '
          'fastest setting of the table (raising it is a loosening)', 's', 1e-3, 60.0),
    Param('load_timeout_s', 1.0, 'Older loads and tyre pressures are stale (loads: the last '
          'one is used; pressures: refused)', 's', 1e-3, 60.0),
    Param('soil_timeout_s', 30.0, 'An older Bekker estimate is reported stale on '
          '/diagnostics (it is still used)', 's', 0.01, 3600.0),
    Param('max_load_n', 1.0e6, 'Loads above this are out of range (refused: the last good '
          'load, which scales p_min, is kept; lowering it is a loosening)', 'N', 1.0, 1e7),
    Param('frame_id', 'wheel', 'header.frame_id of the outputs', read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]

#: The parameters whose change is compared by core.mobility.compare_limits (or, for the
#: three scalars, by the planner loop): safety limits. The planner loop also guards the
#: bounds of its speed and load inputs (``loop.planner.GUARDS``).
LIMIT_PARAMS = ('speed_table_names', 'speed_table_pressures_kpa',
                'speed_table_max_speeds_kmh', 'max_deflection_ratio', 'max_soil_stress_kpa',
                'ctis_min_kpa', 'ctis_max_kpa', 'speed_margin_kmh', 'standstill_speed_mps',
                'advisory_tolerance_kpa')


def build_speed_table(v):
    """SpeedTable from the three table parameters (ParameterError naming what is wrong)."""
    names = list(v['speed_table_names'])
    pressures = [float(p) for p in v['speed_table_pressures_kpa']]
    speeds = [float(s) for s in v['speed_table_max_speeds_kmh']]
    if not len(names) == len(pressures) == len(speeds):
        raise ParameterError(
            f'speed table: speed_table_names ({len(names)}), speed_table_pressures_kpa '
            f'({len(pressures)}) and speed_table_max_speeds_kmh ({len(speeds)}) must have '
            'the same length (set them in one request)')
    return SpeedTable(presets=tuple(Preset(str(n), p, s)
                                    for n, p, s in zip(names, pressures, speeds)))


def build_model(v):
    """MobilityModel from parameter values; ParameterError on a bad table, crossed CTIS
    range or limits that leave no admissible pressure at some speed of the table."""
    check_ctis_range(v)
    stress = v['max_soil_stress_kpa']
    limits = Limits(ctis=Ctis(pressure_min_kpa=v['ctis_min_kpa'],
                              pressure_max_kpa=v['ctis_max_kpa']),
                    speed_table=build_speed_table(v),
                    max_deflection_ratio=v['max_deflection_ratio'],
                    max_stress_kpa=stress if stress > 0.0 else float('inf'))
    model = MobilityModel(flexing=FlexingLoss(coefficient=v['flexing_coefficient'],
                                              pressure_exponent=v['flexing_pressure_exponent']),
                          limits=limits)
    check_reachable(model, v['nominal_load_n'])
    return model
