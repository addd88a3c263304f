"""A vehicle, not a wheel: axles, wheels, the tyre, axle loads, CG height, CTIS layout.

ROS-free. A vehicle is described in a YAML file (``config/vehicles/feda_4x4.yaml`` is the
default, ``feda_6x6.yaml`` an example; the format is in doc/vehicle.md) and loaded by
:func:`load_vehicle`, which names the file and the key of anything wrong, as the soil
library does (``core/profiles.py``).

Loads (doc/vehicle.md, "Axle loads"):

* **Static**: every axle's unladen load (N) plus its share of the payload
  (``payload_n``, a parameter; the shares sum to 1). The vehicle's weight is their sum, so
  the static axle loads sum to it by construction; the CG's longitudinal position follows
  from the moments.
* **Longitudinal load transfer** under an acceleration a (m/s^2, positive forward): for a
  two-axle vehicle the rigid-body balance of Wong, *Theory of Ground Vehicles* (3rd ed.,
  2001), ch. 3 ("normal loads on the axles"; aerodynamic, grade and drawbar terms left out),
  moves dF = m a h / L from the front axle to the rear (m the vehicle's mass, h the CG
  height, L the wheelbase); braking (a < 0) moves it forward.
* **Three or more axles** are statically indeterminate [assumption]: axles that share a
  ``group`` (a tandem bogie) act as one equivalent axle at their load-weighted centre and
  split its load change in proportion to their static loads (an equalising bogie keeps
  the ratio). With two groups (the 6x6: front axle, rear tandem) the transfer between them
  is Wong's dF = m a h / L_g, L_g between the group centres. With more than two groups the
  body is taken as rigid on equally stiff suspensions: dF_g = m a h (x_g - x_mean) /
  sum (x_j - x_mean)^2 (x rearward), which sums to zero, carries the pitching moment
  m a h, and gives Wong's formula for two groups.
* A wheel's load is its axle's load shared equally by the axle's wheels [assumption: no
  lateral transfer; a straight route].

Wheels are named (``fl``, ``fr``, ``rl``, ``rr``, ...): the ROS namespace of a wheel is
``/wheel_<name>``. The CTIS layout is ``per_axle`` (one pressure for each axle's wheels,
as military CTIS presets are front/rear) or ``per_wheel``: :meth:`Vehicle.pressure_groups`.
"""

from dataclasses import dataclass, field, replace
import os
import re

from .compressor import CompressorConfig, FEDA_AIR_VOLUME_M3
from .config_file import ConfigFileError, read_document, Section
from .errors import ParameterError
from .params import check, GRAVITY, Tyre, TYRES
from .profiles import share_directories

#: CTIS layouts.
CTIS_LAYOUTS = ('per_axle', 'per_wheel')
#: The shipped default vehicle (config/vehicles/).
DEFAULT_VEHICLE = 'feda_4x4'

_NAME = re.compile(r'^[a-z0-9_]+$')

#: Keys of a vehicle file, of an axle and of the compressor section.
VEHICLE_KEYS = ('name', 'description', 'source', 'tyre', 'tyre_air_volume_l',
                'cg_height_m', 'payload_n', 'ctis', 'axles', 'compressor')
AXLE_KEYS = ('name', 'position_m', 'wheels', 'static_load_n', 'payload_share', 'group')
COMPRESSOR_KEYS = ('flow_lpm', 'reserve_volume_l', 'reserve_initial_kpa',
                   'reserve_threshold_kpa', 'reserve_max_kpa', 'deflation_rate_kpa_per_s',
                   'brake_air_lps')


def wheel_namespace(wheel):
    """The ROS namespace of a wheel: ``/wheel_<name>``."""
    return f'/wheel_{wheel}'


@dataclass(frozen=True)
class Axle:
    """One axle: its name, longitudinal position (m, rearward from the first axle), its
    wheels, its unladen static load (N), its share of the payload and its load-transfer
    group (a tandem bogie's axles share one; default: its own name)."""

    name: str
    position_m: float
    wheels: tuple
    static_load_n: float
    payload_share: float = 0.0
    group: str = ''

    def __post_init__(self):
        owner = f'Axle {self.name!r}'
        check(owner, 'position_m', self.position_m, 0.0, 100.0)
        check(owner, 'static_load_n', self.static_load_n, 0.0, 1e7, low_open=True)
        check(owner, 'payload_share', self.payload_share, 0.0, 1.0)
        if not self.wheels:
            raise ParameterError(f'{owner}: no wheels')
        object.__setattr__(self, 'wheels', tuple(self.wheels))
        if not self.group:
            object.__setattr__(self, 'group', self.name)


@dataclass(frozen=True)
class Vehicle:
    """A vehicle description (see the module docstring); SI units, positions rearward
    from the first axle. Build with :func:`load_vehicle` or directly (validated)."""

    name: str
    axles: tuple
    tyre: Tyre = TYRES['feda']
    tyre_name: str = 'feda'
    cg_height_m: float = 1.11
    payload_n: float = 0.0
    ctis: str = 'per_axle'
    compressor: CompressorConfig = field(default_factory=CompressorConfig)
    tyre_air_volume_m3: float = FEDA_AIR_VOLUME_M3
    description: str = ''
    source: str = ''
    path: str = ''

    def __post_init__(self):
        owner = f'Vehicle {self.name!r}'
        axles = tuple(self.axles)
        if len(axles) < 2:
            raise ParameterError(f'{owner}: needs at least 2 axles, got {len(axles)}')
        for a, b in zip(axles, axles[1:]):
            if b.position_m <= a.position_m:
                raise ParameterError(f'{owner}: axle {b.name!r} position_m = '
                                     f'{b.position_m:g} must be behind axle {a.name!r} '
                                     f'({a.position_m:g}): list axles front to rear')
        if axles[0].position_m != 0.0:
            raise ParameterError(f'{owner}: the first axle {axles[0].name!r} must be at '
                                 f'position_m = 0 (got {axles[0].position_m:g})')
        names = [a.name for a in axles]
        wheels = [w for a in axles for w in a.wheels]
        for kind, items in (('axle', names), ('wheel', wheels)):
            seen = set()
            for item in items:
                if item in seen:
                    raise ParameterError(f'{owner}: {kind} name {item!r} is used twice')
                seen.add(item)
        shares = sum(a.payload_share for a in axles)
        if abs(shares - 1.0) > 1e-6:
            raise ParameterError(f'{owner}: the payload shares sum to {shares:g}; '
                                 'expected 1')
        check(owner, 'cg_height_m', self.cg_height_m, 0.0, 10.0, low_open=True)
        check(owner, 'payload_n', self.payload_n, 0.0, 1e7)
        check(owner, 'tyre_air_volume_m3', self.tyre_air_volume_m3, 0.0, 100.0,
              low_open=True)
        if self.ctis not in CTIS_LAYOUTS:
            raise ParameterError(f'{owner}: ctis = {self.ctis!r}; expected one of '
                                 + ', '.join(CTIS_LAYOUTS))
        object.__setattr__(self, 'axles', axles)

    # -- geometry -------------------------------------------------------------------------
    @property
    def wheels(self):
        """Every wheel name, front axle first."""
        return tuple(w for a in self.axles for w in a.wheels)

    @property
    def wheelbase_m(self):
        """First to last axle, m."""
        return self.axles[-1].position_m - self.axles[0].position_m

    def axle(self, name):
        """The Axle called ``name``."""
        for a in self.axles:
            if a.name == name:
                return a
        raise ParameterError(f'Vehicle {self.name!r}: no axle {name!r}; axles '
                             + ', '.join(a.name for a in self.axles))

    def axle_of(self, wheel):
        """The Axle a wheel is on."""
        for a in self.axles:
            if wheel in a.wheels:
                return a
        raise ParameterError(f'Vehicle {self.name!r}: no wheel {wheel!r}; wheels '
                             + ', '.join(self.wheels))

    def offset_m(self, wheel):
        """How far a wheel runs behind the first axle, m (its route distance is the first
        axle's minus this)."""
        return self.axle_of(wheel).position_m

    def namespaces(self):
        """wheel -> ROS namespace (``/wheel_fl`` ...)."""
        return {w: wheel_namespace(w) for w in self.wheels}

    def pressure_groups(self):
        """CTIS channel -> its wheels: one per axle (``per_axle``, named as the axle) or one
        per wheel (``per_wheel``), front first."""
        if self.ctis == 'per_axle':
            return {a.name: a.wheels for a in self.axles}
        return {w: (w,) for w in self.wheels}

    def group_of(self, wheel):
        """The CTIS channel of a wheel."""
        for name, wheels in self.pressure_groups().items():
            if wheel in wheels:
                return name
        raise ParameterError(f'Vehicle {self.name!r}: no wheel {wheel!r}')

    def group_offset_m(self, group):
        """Position of a CTIS channel (its axle's), m behind the first axle."""
        return self.offset_m(self.pressure_groups()[group][0])

    def tyre_volumes(self):
        """wheel -> tyre air volume, m^3 (the compressor's)."""
        return {w: self.tyre_air_volume_m3 for w in self.wheels}

    # -- loads ----------------------------------------------------------------------------
    def with_payload(self, payload_n):
        """The same vehicle with another payload (N)."""
        return replace(self, payload_n=payload_n)

    def static_axle_loads(self):
        """axle -> static load (N): unladen + payload share."""
        return {a.name: a.static_load_n + a.payload_share * self.payload_n for a in self.axles}

    @property
    def weight_n(self):
        """The vehicle's weight, N: the sum of the static axle loads."""
        return sum(self.static_axle_loads().values())

    @property
    def mass_kg(self):
        """weight / g (g = 9.81 m/s^2, core.params.GRAVITY)."""
        return self.weight_n / GRAVITY

    @property
    def cg_position_m(self):
        """Longitudinal CG position behind the first axle (moment balance), m."""
        loads = self.static_axle_loads()
        return sum(loads[a.name] * a.position_m for a in self.axles) / self.weight_n

    def transfer_groups(self):
        """Load-transfer group -> its axles, front first."""
        groups = {}
        for a in self.axles:
            groups.setdefault(a.group, []).append(a)
        return groups

    def axle_loads(self, acceleration_mps2=0.0):
        """axle -> load (N) under a longitudinal acceleration (m/s^2, positive forward);
        see the module docstring. ParameterError if an axle would lift off."""
        a = check(f'Vehicle {self.name!r}', 'acceleration_mps2', acceleration_mps2, -50.0,
                  50.0)
        static = self.static_axle_loads()
        loads = dict(static)
        if a == 0.0:
            return loads
        groups = self.transfer_groups()
        g_load = {g: sum(static[x.name] for x in axles) for g, axles in groups.items()}
        g_pos = {g: sum(static[x.name] * x.position_m for x in axles) / g_load[g]
                 for g, axles in groups.items()}
        moment = self.mass_kg * a * self.cg_height_m
        mean = sum(g_pos.values()) / len(g_pos)
        spread = sum((x - mean) ** 2 for x in g_pos.values())
        for g, axles in groups.items():
            change = moment * (g_pos[g] - mean) / spread
            for x in axles:
                loads[x.name] += change * static[x.name] / g_load[g]
        low = min(loads, key=loads.get)
        if loads[low] <= 0.0:
            raise ParameterError(f'Vehicle {self.name!r}: at acceleration {a:g} m/s^2 axle '
                                 f'{low!r} lifts off (load {loads[low]:.0f} N)')
        return loads

    def wheel_loads(self, acceleration_mps2=0.0):
        """wheel -> load (N): its axle's load shared equally by the axle's wheels."""
        loads = self.axle_loads(acceleration_mps2)
        return {w: loads[a.name] / len(a.wheels) for a in self.axles for w in a.wheels}

    def load_transfer_n(self, acceleration_mps2):
        """Load moved onto the last transfer group (N) by ``acceleration_mps2``: Wong's
        m a h / L for two axles."""
        static = self.static_axle_loads()
        loads = self.axle_loads(acceleration_mps2)
        last = list(self.transfer_groups().values())[-1]
        return sum(loads[x.name] - static[x.name] for x in last)

    def as_dict(self):
        """A JSON-ready summary."""
        return {'name': self.name, 'description': self.description, 'source': self.source,
                'tyre': self.tyre_name, 'tyre_air_volume_m3': self.tyre_air_volume_m3,
                'cg_height_m': self.cg_height_m, 'payload_n': self.payload_n,
                'ctis': self.ctis, 'weight_n': self.weight_n, 'mass_kg': self.mass_kg,
                'wheelbase_m': self.wheelbase_m, 'cg_position_m': self.cg_position_m,
                'axles': [{'name': a.name, 'position_m': a.position_m,
                           'wheels': list(a.wheels), 'static_load_n': a.static_load_n,
                           'payload_share': a.payload_share, 'group': a.group}
                          for a in self.axles],
                'static_axle_loads_n': self.static_axle_loads(),
                'namespaces': self.namespaces(),
                'pressure_groups': {k: list(v) for k, v in self.pressure_groups().items()},
                'compressor': self.compressor.__dict__.copy()}


# -- files ------------------------------------------------------------------------------
def vehicle_file(name=DEFAULT_VEHICLE):
    """Path of a shipped vehicle file (``config/vehicles/<name>.yaml``)."""
    candidates = [os.path.join(d, 'config', 'vehicles', f'{name}.yaml')
                  for d in share_directories()]
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise ConfigFileError(f'vehicle file {name}.yaml not found (looked in: '
                          + ', '.join(os.path.normpath(c) for c in candidates) + ')')


def _wrap(section, key, exc):
    """A ParameterError of a dataclass as a ConfigFileError of ``key``."""
    return section.error(key, str(exc))


def _axle(top, index):
    s = top.child('axles', AXLE_KEYS, index)
    name = s.text('name')
    if not _NAME.match(name):
        raise s.error('name', f'{name!r} is invalid; expected [a-z0-9_]+')
    wheels = s.sequence('wheels')
    for w in wheels:
        if not isinstance(w, str) or not _NAME.match(w):
            raise s.error('wheels', f'wheel name {w!r} is invalid; expected [a-z0-9_]+')
    position = s.number('position_m', 0.0, 100.0)
    load = s.number('static_load_n', 0.0, 1e7, low_open=True)
    share = s.number('payload_share', 0.0, 1.0, default=0.0, required=False)
    group = s.text('group', default=name, required=False)
    return Axle(name, position, tuple(wheels), load, share, group)


def _compressor(top):
    if not top.has('compressor'):
        return CompressorConfig()
    s = top.child('compressor', COMPRESSOR_KEYS)
    values = {}
    for key in COMPRESSOR_KEYS:
        value = s.number(key, 0.0, None, required=False)
        if value is not None:
            values[key] = value
    try:
        return CompressorConfig(**values)
    except ParameterError as exc:
        key = next((k for k in COMPRESSOR_KEYS if f'.{k}' in str(exc)), 'compressor')
        raise ConfigFileError(f'{s.prefix}: key {key!r}: {exc}') from None


def parse_vehicle(document, path='<memory>'):
    """A :class:`Vehicle` from a parsed vehicle document (errors name ``path`` and key)."""
    top = Section(document, path, '', VEHICLE_KEYS)
    name = top.text('name')
    if not _NAME.match(name):
        raise top.error('name', f'{name!r} is invalid; expected [a-z0-9_]+')
    tyre_name = top.text('tyre', default='feda', required=False)
    if tyre_name not in TYRES:
        raise top.error('tyre', f'unknown tyre {tyre_name!r}; known tyres: '
                                + ', '.join(sorted(TYRES)))
    tyre = TYRES[tyre_name]
    axles_raw = top.sequence('axles', min_length=2)
    axles = [_axle(top, i) for i in range(len(axles_raw))]
    for i, (a, b) in enumerate(zip(axles, axles[1:])):
        if b.position_m <= a.position_m:
            raise ConfigFileError(
                f'{path}: axles[{i + 1}]: key \'position_m\': {b.position_m:g} is not behind '
                f'axle {a.name!r} at {a.position_m:g} (the wheelbase must be positive; '
                'list axles front to rear)')
    if axles[0].position_m != 0.0:
        raise ConfigFileError(f'{path}: axles[0]: key \'position_m\': the first axle must '
                              f'be at 0 (got {axles[0].position_m:g})')
    # The FEDA's volume is core.compressor's estimate; another tyre must state its own.
    volume_l = top.number('tyre_air_volume_l', 0.0, 1e5, low_open=True,
                          required=tyre_name != 'feda')
    volume = FEDA_AIR_VOLUME_M3 if volume_l is None else volume_l / 1000.0
    fields = dict(
        name=name, axles=tuple(axles), tyre=tyre, tyre_name=tyre_name,
        cg_height_m=top.number('cg_height_m', 0.0, 10.0, low_open=True),
        payload_n=top.number('payload_n', 0.0, 1e7, default=0.0, required=False),
        ctis=top.text('ctis', CTIS_LAYOUTS, default='per_axle', required=False),
        compressor=_compressor(top), tyre_air_volume_m3=volume,
        description=top.text('description', default='', required=False),
        source=top.text('source', default='', required=False), path=str(path))
    try:
        return Vehicle(**fields)
    except ParameterError as exc:
        text = str(exc)
        key = ('axles' if 'axle' in text or 'wheel' in text or 'payload shares' in text
               else next((k for k in VEHICLE_KEYS if k in text), 'axles'))
        raise ConfigFileError(f'{path}: key {key!r}: {text}') from None


def load_vehicle(path=None, payload_n=None):
    """Load a vehicle file (default: the shipped ``feda_4x4``); ``payload_n`` overrides
    the file's payload. ConfigFileError names the file and the key of any problem."""
    path = vehicle_file() if path is None else path
    vehicle = parse_vehicle(read_document(path, 'vehicle file'), path)
    if payload_n is not None:
        try:
            vehicle = vehicle.with_payload(payload_n)
        except ParameterError as exc:
            raise ConfigFileError(f'{path}: key \'payload_n\': {exc}') from None
    return vehicle


def transfer_two_axles_n(mass_kg, acceleration_mps2, cg_height_m, wheelbase_m):
    """Wong's two-axle load transfer dF = m a h / L, N (for checks)."""
    return mass_kg * acceleration_mps2 * cg_height_m / wheelbase_m


__all__ = ['Axle', 'CTIS_LAYOUTS', 'ConfigFileError', 'DEFAULT_VEHICLE', 'load_vehicle',
           'parse_vehicle', 'transfer_two_axles_n', 'Vehicle', 'vehicle_file',
           'wheel_namespace']
