"""Parameter schema of the vehicle planner (doc/vehicle_nodes.md; the decision: doc/vehicle.md).

The decision's defaults are the core's (``core.vehicle_planner.PlannerConfig``). The safety
limits (the speed table p_min(v), the deflection limit, the compaction limit, the CTIS
range, the speed margin, the standstill threshold and the advisory tolerance) are the
single-wheel planner's parameters (``schemas/planner.py``: the same names, defaults, ranges
and the same mobility model, ``build_model``), applied to every wheel, with the same rule:
tightened at any time, loosened only at standstill (``loop/limit_guard.py``).
"""

from ..core.vehicle_planner import PlannerConfig
from .common import EXECUTOR_PARAM, REALTIME_PRIORITY_PARAM
from .param import Param
from .planner import build_model, LIMIT_PARAMS, SCHEMA as PLANNER_SCHEMA

_CFG = PlannerConfig()
_PLANNER = {p.name: p for p in PLANNER_SCHEMA}
#: The planner parameters the vehicle's mobility model is built with besides the limits
#: (their defaults: the flexing loss, the strength profile, ...).
_PLANNER_DEFAULTS = {p.name: p.default for p in PLANNER_SCHEMA}

SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    Param('vehicle_file', '', 'Vehicle description (YAML, doc/vehicle.md); empty: the '
          'shipped feda_4x4', read_only=True),
    Param('payload_n', -1.0, 'Payload (N) instead of the vehicle file\'s; negative: the '
          'file\'s', 'N', -1.0, 1e6, read_only=True),
    Param('preview', _CFG.preview, 'Preview from the first axle: a channel behind it starts '
          'its change before it reaches a soil the first axle has estimated'),
    Param('preview_margin_s', _CFG.preview_margin_s, 'Lead time added to the pressure '
          'change\'s own duration (the CTIS lag\'s time constant)', 's', 0.0, 600.0),
    Param('compressor_budget', _CFG.compressor_budget, 'Safety rises first; no rise the '
          'compressor cannot finish before a lower-optimum soil ahead'),
    Param('deadband_kpa', _CFG.deadband_kpa, 'Changes smaller than this are not started',
          'kPa', 0.0, 100.0),
    Param('decision_period_s', 0.1, 'Period of the decision and of every wheel\'s '
          'command/tyre_pressure (node clock)', 's', 0.01, 10.0, read_only=True),
    Param('speed_timeout_s', 0.5, 'An older vehicle speed is stale: the decision assumes '
          'the speed table\'s fastest setting', 's', 0.001, 60.0),
    Param('frame_id', 'base_link', 'header.frame_id of the outputs', read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
    # -- safety limits: the single-wheel planner's (tighten any time; loosen at standstill)
    *[_PLANNER[name] for name in LIMIT_PARAMS],
]


def build_vehicle_model(values, vehicle):
    """The MobilityModel of every wheel from the limit parameters (the single-wheel
    planner's ``build_model``, its other parameters at their defaults), checked to leave an
    admissible pressure at every wheel's static load; ParameterError naming the bound."""
    base = dict(_PLANNER_DEFAULTS, **{name: values[name] for name in LIMIT_PARAMS})
    model = None
    for load in sorted(set(vehicle.wheel_loads().values())):
        model = build_model(dict(base, nominal_load_n=load))
    return model


def load_planner_vehicle(values):
    """The Vehicle of the parameter values (ConfigFileError names file and key)."""
    from ..core.vehicle import load_vehicle
    payload = values['payload_n']
    return load_vehicle(values['vehicle_file'] or None,
                        payload_n=None if payload < 0 else payload)
