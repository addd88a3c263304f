"""A route: the soil along the path by distance, and a scripted speed profile.

ROS-free. A route file (``config/routes/demo_route.yaml``; format in doc/vehicle.md) lists

* ``segments``: contiguous soil segments ``{from_m, to_m, soil}`` starting at 0 (a gap or
  an overlap is an error), every soil a name of the soil library;
* ``speed_profile``: points ``{distance_m, speed_kmh}`` from 0 to the route's end. Between
  two points the vehicle accelerates uniformly (v^2 linear in distance), so it can start
  and stop at rest and its acceleration, which the axle loads need
  (``core.vehicle.Vehicle.axle_loads``), is piecewise constant [assumption: the drive is
  scripted this way].

Distances are those of the **first axle** (the vehicle's reference point). A wheel
``offset`` metres behind it (``Vehicle.offset_m``) is at ``distance_at(t) - offset``: it
meets each soil change offset / v later than the front. Before the start line (a negative
distance) a wheel stands on the first segment's soil; after the end the vehicle keeps the
final speed on the last soil (the rear axle has to reach the end too).

:func:`wheel_schedules` turns a vehicle and a route into per-wheel, time-based schedules
(soil changes as the simulator's ``terrain_sequence`` entries ``"TIME_S:PROFILE"``, loads
against time) for a simulator that plays a terrain sequence in time.
"""

from bisect import bisect_right
from dataclasses import dataclass
import math
import os

import numpy as np

from .config_file import ConfigFileError, read_document, Section
from .errors import ParameterError
from .params import check
from .profiles import load_library, share_directories

KMH = 3.6
#: The shipped demo route (config/routes/).
DEFAULT_ROUTE = 'demo_route'

ROUTE_KEYS = ('name', 'description', 'segments', 'speed_profile')
SEGMENT_KEYS = ('from_m', 'to_m', 'soil')
SPEED_KEYS = ('distance_m', 'speed_kmh')


@dataclass(frozen=True)
class Segment:
    """A stretch of one soil, [start_m, end_m)."""

    start_m: float
    end_m: float
    soil: str


@dataclass(frozen=True)
class SpeedPoint:
    """A speed (m/s) at a distance (m)."""

    distance_m: float
    speed_mps: float


class Route:
    """Soil by distance and the scripted drive (see the module docstring).

    ``segments``: contiguous :class:`Segment` from 0; ``speed_points``: :class:`SpeedPoint`
    from 0 to the last segment's end, strictly increasing in distance, speeds >= 0, no two
    consecutive zeros. ParameterError otherwise.
    """

    def __init__(self, name, segments, speed_points, description='', path=''):
        self.name, self.description, self.path = name, description, path
        self.segments = tuple(segments)
        self.speed_points = tuple(speed_points)
        if not self.segments:
            raise ParameterError(f'Route {name!r}: no segments')
        if self.segments[0].start_m != 0.0:
            raise ParameterError(f'Route {name!r}: the first segment starts at '
                                 f'{self.segments[0].start_m:g} m; expected 0')
        for i, seg in enumerate(self.segments):
            if seg.end_m <= seg.start_m:
                raise ParameterError(f'Route {name!r}: segment {i} ends at {seg.end_m:g} m, '
                                     f'not after its start {seg.start_m:g} m')
        for i, (a, b) in enumerate(zip(self.segments, self.segments[1:])):
            if b.start_m > a.end_m:
                raise ParameterError(f'Route {name!r}: gap between segment {i} (ends at '
                                     f'{a.end_m:g} m) and segment {i + 1} (starts at '
                                     f'{b.start_m:g} m)')
            if b.start_m < a.end_m:
                raise ParameterError(f'Route {name!r}: segment {i + 1} (starts at '
                                     f'{b.start_m:g} m) overlaps segment {i} (ends at '
                                     f'{a.end_m:g} m)')
        pts = self.speed_points
        if len(pts) < 2:
            raise ParameterError(f'Route {name!r}: the speed profile needs >= 2 points')
        if pts[0].distance_m != 0.0 or pts[-1].distance_m != self.length_m:
            raise ParameterError(f'Route {name!r}: the speed profile must run from 0 to the '
                                 f'route end {self.length_m:g} m (got {pts[0].distance_m:g}'
                                 f'-{pts[-1].distance_m:g} m)')
        for i, (a, b) in enumerate(zip(pts, pts[1:])):
            if b.distance_m <= a.distance_m:
                raise ParameterError(f'Route {name!r}: speed point {i + 1} at '
                                     f'{b.distance_m:g} m is not after point {i}')
            if a.speed_mps == 0.0 and b.speed_mps == 0.0:
                raise ParameterError(f'Route {name!r}: speed points {i} and {i + 1} are both '
                                     'zero: the vehicle never covers that stretch')
        for p in pts:
            check(f'Route {name!r}', 'speed_mps', p.speed_mps, 0.0, 100.0)
        # Piecewise constant acceleration: per interval (t0, s0, v0, a, t1).
        t, self._t0, self._s0, self._v0, self._a = 0.0, [], [], [], []
        for a, b in zip(pts, pts[1:]):
            ds = b.distance_m - a.distance_m
            acc = (b.speed_mps ** 2 - a.speed_mps ** 2) / (2.0 * ds)
            self._t0.append(t)
            self._s0.append(a.distance_m)
            self._v0.append(a.speed_mps)
            self._a.append(acc)
            t += 2.0 * ds / (a.speed_mps + b.speed_mps)
        self.duration_s = t
        self._starts = [s.start_m for s in self.segments]

    # -- soil -----------------------------------------------------------------------------
    @property
    def length_m(self):
        """The route's length (end of the last segment), m."""
        return self.segments[-1].end_m

    @property
    def soils(self):
        """The soil names in route order (repeats kept)."""
        return tuple(s.soil for s in self.segments)

    def soil_at(self, distance_m):
        """The soil at a route distance (first soil before 0, last after the end)."""
        i = bisect_right(self._starts, distance_m) - 1
        return self.segments[max(i, 0)].soil

    def boundaries(self):
        """(distance m, new soil) of every soil change along the route."""
        return [(b.start_m, b.soil) for a, b in zip(self.segments, self.segments[1:])
                if b.soil != a.soil]

    # -- the drive ------------------------------------------------------------------------
    def _interval(self, t):
        return max(bisect_right(self._t0, t) - 1, 0)

    def _state(self, t_s):
        t = check(f'Route {self.name!r}', 't_s', t_s, 0.0, None)
        if t >= self.duration_s:
            v_end = self.speed_points[-1].speed_mps
            return self.length_m + v_end * (t - self.duration_s), v_end, 0.0
        i = self._interval(t)
        tau = t - self._t0[i]
        v0, a = self._v0[i], self._a[i]
        return self._s0[i] + v0 * tau + 0.5 * a * tau * tau, max(v0 + a * tau, 0.0), a

    def distance_at(self, t_s):
        """The first axle's route distance at time t (s from the start), m."""
        return self._state(t_s)[0]

    def speed_at(self, t_s):
        """The speed at time t, m/s."""
        return self._state(t_s)[1]

    def acceleration_at(self, t_s):
        """The longitudinal acceleration at time t, m/s^2 (constant between speed points;
        the one of the interval that starts at t)."""
        return self._state(t_s)[2]

    def time_at(self, distance_m):
        """When the first axle reaches ``distance_m`` (0 for distances <= 0), s."""
        d = check(f'Route {self.name!r}', 'distance_m', distance_m)
        if d <= 0.0:
            return 0.0
        if d >= self.length_m:
            v_end = self.speed_points[-1].speed_mps
            if d == self.length_m:
                return self.duration_s
            if v_end == 0.0:
                return math.inf
            return self.duration_s + (d - self.length_m) / v_end
        i = bisect_right(self._s0, d) - 1
        ds = d - self._s0[i]
        v0, a = self._v0[i], self._a[i]
        # Stable root of s = v0 tau + a tau^2 / 2.
        return self._t0[i] + 2.0 * ds / (v0 + math.sqrt(max(v0 * v0 + 2.0 * a * ds, 0.0)))

    def speed_schedule(self):
        """(time s, speed m/s) at every speed point: between them the speed is linear in
        time (uniform acceleration), so a simulator that interpolates speed linearly in
        time between these points drives exactly this route."""
        return tuple((self.time_at(p.distance_m), p.speed_mps) for p in self.speed_points)

    def speed_profile_entries(self):
        """:meth:`speed_schedule` as ``"TIME_S:SPEED_MPS"`` strings."""
        return tuple(f'{t:.6f}:{v:.6f}' for t, v in self.speed_schedule())

    def soil_under(self, offset_m, t_s):
        """The soil under a wheel ``offset_m`` behind the first axle at time t."""
        return self.soil_at(self.distance_at(t_s) - offset_m)

    def changes(self, offset_m=0.0):
        """(time s, soil) of every soil change a wheel ``offset_m`` behind the first axle
        meets, after its first soil (``soil_at(-offset)``); inf times are left out."""
        out = []
        for distance, soil in self.boundaries():
            t = self.time_at(distance + offset_m)
            if t > 0.0 and math.isfinite(t):
                out.append((t, soil))
        return out

    def sample(self, dt_s, until_s=None):
        """Times (0, dt, ... and the end, default the route's duration) with the distance,
        speed and acceleration at each: four arrays."""
        dt = check(f'Route {self.name!r}', 'dt_s', dt_s, 0.0, None, low_open=True)
        end = self.duration_s if until_s is None else until_s
        times = np.arange(0.0, end + 0.5 * dt, dt)
        times = times[times <= end]
        if end - times[-1] > 1e-9 * max(end, 1.0):
            times = np.append(times, end)          # the last sample at the end
        states = np.array([self._state(t) for t in times])
        return times, states[:, 0], states[:, 1], states[:, 2]

    def as_dict(self):
        """JSON-ready summary."""
        return {'name': self.name, 'description': self.description,
                'length_m': self.length_m, 'duration_s': self.duration_s,
                'segments': [{'from_m': s.start_m, 'to_m': s.end_m, 'soil': s.soil}
                             for s in self.segments],
                'speed_profile': [{'distance_m': p.distance_m, 'speed_kmh': p.speed_mps * KMH}
                                  for p in self.speed_points]}


# -- files ------------------------------------------------------------------------------
def route_file(name=DEFAULT_ROUTE):
    """Path of a shipped route file (``config/routes/<name>.yaml``)."""
    candidates = [os.path.join(d, 'config', 'routes', f'{name}.yaml')
                  for d in share_directories()]
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise ConfigFileError(f'route file {name}.yaml not found (looked in: '
                          + ', '.join(os.path.normpath(c) for c in candidates) + ')')


def parse_route(document, path='<memory>', library=None):
    """A :class:`Route` from a parsed route document; every soil must be in ``library``
    (default: the shipped soil library). Errors name ``path`` and the key."""
    library = load_library() if library is None else library
    top = Section(document, path, '', ROUTE_KEYS)
    name = top.text('name', default=os.path.splitext(os.path.basename(str(path)))[0],
                    required=False)
    segments = []
    for i in range(len(top.sequence('segments'))):
        s = top.child('segments', SEGMENT_KEYS, i)
        start, end = s.number('from_m', 0.0), s.number('to_m', 0.0)
        soil = s.text('soil')
        if soil not in library:
            raise s.error('soil', f'unknown soil profile {soil!r}; known profiles: '
                                  + ', '.join(sorted(library)))
        if end <= start:
            raise s.error('to_m', f'{end:g} m is not after from_m {start:g} m')
        if i == 0 and start != 0.0:
            raise s.error('from_m', f'the route starts at 0, got {start:g} m')
        if segments:
            before = segments[-1].end_m
            if start > before:
                raise s.error('from_m', f'{start:g} m leaves a gap after segments[{i - 1}], '
                                        f'which ends at {before:g} m')
            if start < before:
                raise s.error('from_m', f'{start:g} m overlaps segments[{i - 1}], which ends '
                                        f'at {before:g} m')
        segments.append(Segment(start, end, soil))
    points = []
    length = segments[-1].end_m
    raw = top.sequence('speed_profile', min_length=2)
    for i in range(len(raw)):
        s = top.child('speed_profile', SPEED_KEYS, i)
        d = s.number('distance_m', 0.0, length)
        v = s.number('speed_kmh', 0.0, 300.0)
        if i == 0 and d != 0.0:
            raise s.error('distance_m', f'the speed profile starts at 0, got {d:g} m')
        if i == len(raw) - 1 and d != length:
            raise s.error('distance_m', f'the speed profile ends at the route end '
                                        f'{length:g} m, got {d:g} m')
        if points and d <= points[-1].distance_m:
            raise s.error('distance_m', f'{d:g} m is not after the previous point '
                                        f'({points[-1].distance_m:g} m)')
        if points and v == 0.0 and points[-1].speed_mps == 0.0:
            raise s.error('speed_kmh', 'two consecutive zero speeds: the vehicle never '
                                       'covers that stretch')
        points.append(SpeedPoint(d, v / KMH))
    try:
        return Route(name, segments, points, top.text('description', default='',
                                                      required=False), str(path))
    except ParameterError as exc:
        raise ConfigFileError(f'{path}: {exc}') from None


def load_route(path=None, library=None):
    """Load a route file (default: the shipped ``demo_route``)."""
    path = route_file() if path is None else path
    return parse_route(read_document(path, 'route file'), path, library)


@dataclass(frozen=True)
class WheelSchedule:
    """A wheel's drive in time: its namespace, offset behind the first axle (m), its first
    soil, its soil changes (time s, soil) and as ``terrain_sequence`` entries
    ``"TIME_S:PROFILE"``, and its load (N) and speed (m/s) at ``times_s``."""

    wheel: str
    namespace: str
    offset_m: float
    initial_soil: str
    changes: tuple
    terrain_sequence: tuple
    times_s: np.ndarray
    loads_n: np.ndarray
    speeds_mps: np.ndarray


def wheel_schedules(vehicle, route, dt_s=0.1, until_s=None):
    """wheel -> :class:`WheelSchedule` for driving ``route`` with ``vehicle``; loads with
    the longitudinal transfer of the route's acceleration. ``until_s`` default: until the
    last axle reaches the route's end, or the route's duration when the vehicle stops at
    the end (the rear axle then stands a wheelbase short of it)."""
    if until_s is None:
        until_s = route.time_at(route.length_m + vehicle.wheelbase_m)
        if not math.isfinite(until_s):
            until_s = route.duration_s
    times, _, speeds, accels = route.sample(dt_s, until_s)
    per_accel = {}
    loads = {w: np.empty(times.size) for w in vehicle.wheels}
    for k, a in enumerate(accels):
        key = float(a)
        if key not in per_accel:
            per_accel[key] = vehicle.wheel_loads(key)
        for w, value in per_accel[key].items():
            loads[w][k] = value
    out = {}
    for w in vehicle.wheels:
        offset = vehicle.offset_m(w)
        changes = tuple((t, s) for t, s in route.changes(offset) if t <= until_s)
        out[w] = WheelSchedule(w, vehicle.namespaces()[w], offset, route.soil_at(-offset),
                               changes, tuple(f'{t:.3f}:{s}' for t, s in changes), times,
                               loads[w], speeds)
    return out
