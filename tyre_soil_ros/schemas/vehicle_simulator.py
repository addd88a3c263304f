"""Parameter schema of the vehicle simulator and the vehicle, route and wheels it builds.

The vehicle simulator hosts one simulator node per wheel (``/wheel_<id>/simulator``, the
single-wheel node, paused: the vehicle steps it) and the vehicle's own node
(``/vehicle_simulator``). Its rates are the vehicle's (doc/vehicle_nodes.md, "Rates"): the
plant still steps at 1 ms, in batches of 20 ms; the position sensors run at 50 Hz, the
load at 50 Hz, pressure and speed at 20 Hz, the truth at 10 Hz.
"""

from ..core.errors import ParameterError
from ..core.plant import PLANTS
from ..core.profiles import load_library
from .common import EXECUTOR_PARAM, REALTIME_PRIORITY_PARAM
from .param import Param

#: The wheel simulator's rate parameters the vehicle sets on every wheel, with its values.
WHEEL_RATES = ('wheel_rate_hz', 'deflection_rate_hz', 'load_rate_hz', 'pressure_rate_hz',
               'truth_rate_hz', 'speed_rate_hz')

SCHEMA = [
    EXECUTOR_PARAM,
    REALTIME_PRIORITY_PARAM,
    Param('vehicle_file', '', 'Vehicle description (YAML, doc/vehicle.md); empty: the '
          'shipped feda_4x4', read_only=True),
    Param('route_file', '', 'Route (YAML, doc/vehicle.md); empty: the shipped demo_route',
          read_only=True),
    Param('payload_n', -1.0, 'Payload (N) instead of the vehicle file\'s; negative: the '
          'file\'s', 'N', -1.0, 1e6, read_only=True),
    Param('route_start_s', 0.0, 'Route time at the start of the simulation (a run can start '
          'part-way along the route, at the speed and soils of that time)', 's', 0.0, 1e5,
          read_only=True),
    Param('plant', 'pressure', 'Plant model of every wheel', choices=PLANTS, read_only=True),
    Param('internal_step_s', 0.001, 'Fixed internal integration step of every wheel\'s '
          'plant', 's', 1e-5, 0.01, read_only=True),
    Param('update_period_s', 0.02, 'Period of the wall-clock timer that advances the '
          'vehicle (every wheel by the same steps, in one batch)', 's', 1e-3, 0.1,
          read_only=True),
    Param('real_time_factor', 1.0, 'Simulated seconds per wall second', '', 0.01, 100.0),
    Param('paused', False, 'Stop advancing the vehicle'),
    Param('publish_clock', False, 'Publish /clock with the simulated time and stamp every '
          'message with it (the other nodes then run with use_sim_time)', read_only=True),
    Param('noise_seed', 0, 'Seed of the first wheel\'s sensor noise (wheel i: seed + i)', '',
          0, 2**31 - 64, read_only=True),
    Param('wheel_rate_hz', 50.0, 'Rate of every wheel\'s sensors/wheel', 'Hz', 0.1, 1e4,
          read_only=True),
    Param('deflection_rate_hz', 50.0, 'Rate of every wheel\'s sensors/deflection', 'Hz', 0.1,
          1e4, read_only=True),
    Param('load_rate_hz', 50.0, 'Rate of every wheel\'s sensors/load', 'Hz', 0.1, 1e4,
          read_only=True),
    Param('pressure_rate_hz', 20.0, 'Rate of every wheel\'s sensors/tyre_pressure', 'Hz',
          0.1, 1e4, read_only=True),
    Param('truth_rate_hz', 10.0, 'Rate of every wheel\'s ground_truth/*', 'Hz', 0.1, 1e4,
          read_only=True),
    Param('speed_rate_hz', 20.0, 'Rate of every wheel\'s sensors/speed', 'Hz', 0.1, 1e4,
          read_only=True),
    Param('vehicle_rate_hz', 10.0, 'Rate of the vehicle topics (vehicle/speed, '
          'vehicle/distance, vehicle/compressor/reserve, vehicle/wheel_states)', 'Hz', 0.1,
          1e3, read_only=True),
    Param('frame_id', 'base_link', 'header.frame_id of the vehicle topics', read_only=True),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics (wall clock)', 's', 0.05,
          60.0, read_only=True),
]


def load_vehicle_and_route(values):
    """(Vehicle, Route) of the parameter values; ConfigFileError/ParameterError name the file
    and the key."""
    from ..core.route import load_route
    from ..core.vehicle import load_vehicle
    payload = values['payload_n']
    vehicle = load_vehicle(values['vehicle_file'] or None,
                           payload_n=None if payload < 0 else payload)
    route = load_route(values['route_file'] or None, library=load_library())
    if values['route_start_s'] >= route.duration_s:
        raise ParameterError(f'route_start_s = {values["route_start_s"]:g} is at or after '
                             f'the end of route {route.name!r} ({route.duration_s:.1f} s)')
    return vehicle, route


def wheel_parameters(values, index, soil, pressure_kpa=276.0):
    """The parameters of wheel ``index``'s simulator node on ``soil`` at ``pressure_kpa``
    (its start): paused (the vehicle steps it), no actuation of its own (the vehicle's CTIS
    moves its pressure), a constant load and speed (the vehicle sets both every batch), the
    vehicle's rates and time."""
    out = {'plant': values['plant'], 'actuation': 'none', 'paused': True,
           'nominal_pressure_kpa': float(pressure_kpa),
           'load_scenario': 'constant', 'speed_scenario': 'constant',
           'soil_profile': soil, 'internal_step_s': values['internal_step_s'],
           'update_period_s': 0.1, 'publish_clock': values['publish_clock'],
           'noise_seed': values['noise_seed'] + index}
    out.update({key: values[key] for key in WHEEL_RATES})
    return out
