"""Parameter schema of the vehicle planner (doc/vehicle_nodes.md; the decision: doc/vehicle.md).

The defaults are the core's (``core.vehicle_planner.PlannerConfig``). The safety limits (the
speed table, the deflection limit, the CTIS range) are the mobility model's defaults
(``core.mobility.MobilityModel``) and are not parameters of this node: they cannot be
loosened over DDS at all.
"""

from ..core.vehicle_planner import PlannerConfig
from .common import EXECUTOR_PARAM
from .param import Param

_CFG = PlannerConfig()

SCHEMA = [
    EXECUTOR_PARAM,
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
    Param('speed_margin_kmh', _CFG.speed_margin_kmh, 'The speed table is applied at the '
          'measured speed plus this (raising it is always safe)', 'km/h', 5.0, 100.0),
    Param('advisory_tolerance_kpa', _CFG.advisory_tolerance_kpa, 'The speed advisory counts '
          'a measured pressure this far below a setting as that setting', 'kPa', 0.0, 3.0),
    Param('deadband_kpa', _CFG.deadband_kpa, 'Changes smaller than this are not started',
          'kPa', 0.0, 100.0),
    Param('decision_period_s', 0.1, 'Period of the decision and of every wheel\'s '
          'command/tyre_pressure (node clock)', 's', 0.01, 10.0, read_only=True),
    Param('speed_timeout_s', 0.5, 'An older vehicle speed is stale: the decision assumes '
          'the speed table\'s fastest setting', 's', 0.001, 60.0),
    Param('frame_id', 'base_link', 'header.frame_id of the outputs', read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]


def load_planner_vehicle(values):
    """The Vehicle of the parameter values (ConfigFileError names file and key)."""
    from ..core.vehicle import load_vehicle
    payload = values['payload_n']
    return load_vehicle(values['vehicle_file'] or None,
                        payload_n=None if payload < 0 else payload)
