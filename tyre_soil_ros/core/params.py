"""Validated, immutable parameter sets of the tyre-soil model (SI units throughout).

Three frozen dataclasses hold everything the physics needs:

* :class:`Tyre`: the wheel (tyre + rim) and its pressure-dependent stiffness and damping
  (DATASHEET section 5, FEDA 335/65R22.5 data from the Project Chrono vehicle models);
* :class:`Soil`: a Bekker/Mohr-Coulomb soil profile (DATASHEET section 4, Wong's Table 2.3);
* :class:`ModelElements`: the resolved lumped elements of the three-mass model
  (Mw, Kt, Ct, Ms, Cs, Ks, Mss, Kss) of Emam et al. (2011).

Every field is checked once, in ``__post_init__``, by :func:`check`: a non-finite, wrongly
typed or out-of-range value raises :class:`ParameterError` naming the field, the value and
the allowed range.
"""

from dataclasses import asdict, dataclass, fields
import math

from .errors import ParameterError

#: Standard gravity, m/s^2 (used to turn a unit weight in N/m^3 into a density).
GRAVITY = 9.81

#: Pascal per kilopascal.
KPA = 1000.0


def check(owner, name, value, low=None, high=None, *, low_open=False, high_open=False):
    """Return ``value`` as float if it is finite and inside the range, else raise.

    ``low``/``high`` are inclusive unless ``low_open``/``high_open``. The error names
    ``owner.name``, the value and the range, e.g.
    ``Soil.n = -1.0 is out of range; expected 0 < n <= 3``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(
            f'{owner}.{name} has the wrong type; expected a number instead of '
            f'{type(value).__name__} ({value!r})')
    value = float(value)
    lo_op = '<' if low_open else '<='
    hi_op = '<' if high_open else '<='
    bounds = ' '.join(
        part for part in (
            f'{low:g} {lo_op}' if low is not None else '',
            name,
            f'{hi_op} {high:g}' if high is not None else '') if part)
    if not math.isfinite(value):
        raise ParameterError(f'{owner}.{name} = {value} is not finite; expected {bounds}')
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        raise ParameterError(f'{owner}.{name} = {value:g} is out of range; expected {bounds}')
    return value


class _Validated:
    """Mixin: validate every field against the class's ``_BOUNDS`` table at construction."""

    _BOUNDS = {}

    def __post_init__(self):
        for f in fields(self):
            spec = self._BOUNDS.get(f.name)
            if spec is None:
                continue
            low, high, low_open, high_open = spec
            value = check(type(self).__name__, f.name, getattr(self, f.name), low, high,
                          low_open=low_open, high_open=high_open)
            object.__setattr__(self, f.name, value)

    def as_dict(self):
        """Return the fields as a plain dict (for JSON output and logging)."""
        return asdict(self)


def _pos(high=None):
    """Bounds of a strictly positive quantity."""
    return (0.0, high, True, False)


def _nonneg(high=None):
    """Bounds of a non-negative quantity."""
    return (0.0, high, False, False)


@dataclass(frozen=True)
class Tyre(_Validated):
    """A wheel: tyre plus rim, with stiffness and damping affine in inflation pressure.

    ``Kt(p) = kt_ref_n_per_m + kt_slope_n_per_m_per_kpa * (p - pressure_ref_kpa)`` and the same
    for Ct. Defaults: FEDA 335/65R22.5 (Project Chrono), reference point 276 kPa with
    Kt = 406 520 N/m, Ct = 637.6 N s/m; slopes from the linear fit over 276-655 kPa
    (DATASHEET section 5: 1.166 kN/m and 0.745 N s/m per kPa).
    """

    name: str = 'FEDA 335/65R22.5'
    mass_kg: float = 74.2                 # tyre 55.4 kg + rim 18.8 kg
    radius_m: float = 0.4987              # unloaded radius R0
    width_m: float = 0.335                # section width b
    pressure_ref_kpa: float = 276.0
    kt_ref_n_per_m: float = 406_520.0
    ct_ref_ns_per_m: float = 637.6
    kt_slope_n_per_m_per_kpa: float = 1166.0
    ct_slope_ns_per_m_per_kpa: float = 0.745
    nominal_load_n: float = 16_929.0      # Chrono's nominal load at the reference pressure
    pressure_min_kpa: float = 60.0        # validity range of Kt(p), Ct(p) (and CTIS limits)
    pressure_max_kpa: float = 700.0

    _BOUNDS = {
        'mass_kg': _pos(1e4),
        'radius_m': _pos(5.0),
        'width_m': _pos(3.0),
        'pressure_ref_kpa': _pos(2000.0),
        'kt_ref_n_per_m': _pos(1e9),
        'ct_ref_ns_per_m': _nonneg(1e7),
        'kt_slope_n_per_m_per_kpa': _nonneg(1e7),
        'ct_slope_ns_per_m_per_kpa': _nonneg(1e5),
        'nominal_load_n': _pos(1e7),
        'pressure_min_kpa': _pos(2000.0),
        'pressure_max_kpa': _pos(2000.0),
    }

    def __post_init__(self):
        super().__post_init__()
        if self.pressure_min_kpa >= self.pressure_max_kpa:
            raise ParameterError(
                f'Tyre.pressure_min_kpa = {self.pressure_min_kpa:g} must be below '
                f'Tyre.pressure_max_kpa = {self.pressure_max_kpa:g}')
        # Kt and Ct must stay positive over the whole validity range.
        low = self.pressure_min_kpa
        if self.stiffness(low) <= 0.0 or self.damping(low) < 0.0:
            raise ParameterError(
                f'Tyre Kt(p) or Ct(p) is not positive at pressure_min_kpa = {low:g}; '
                'lower the slopes or raise the minimum pressure')

    def _pressure(self, pressure_kpa):
        return check('Tyre', 'pressure_kpa', pressure_kpa, self.pressure_min_kpa,
                     self.pressure_max_kpa)

    def stiffness(self, pressure_kpa=None):
        """Radial stiffness Kt in N/m at ``pressure_kpa`` (default: the reference pressure)."""
        if pressure_kpa is None:
            return self.kt_ref_n_per_m
        dp = self._pressure(pressure_kpa) - self.pressure_ref_kpa
        return self.kt_ref_n_per_m + self.kt_slope_n_per_m_per_kpa * dp

    def damping(self, pressure_kpa=None):
        """Radial damping Ct in N s/m at ``pressure_kpa`` (default: the reference pressure)."""
        if pressure_kpa is None:
            return self.ct_ref_ns_per_m
        dp = self._pressure(pressure_kpa) - self.pressure_ref_kpa
        return self.ct_ref_ns_per_m + self.ct_slope_ns_per_m_per_kpa * dp


#: The FEDA tyre of the DATASHEET reference case.
FEDA = Tyre()

#: HMMWV tyre (Project Chrono data, DATASHEET section 5); Kt, Ct at its rated pressure,
#: pressure dependence not published: the FEDA slopes scaled by Kt are used.
HMMWV = Tyre(name='HMMWV 37x12.5R16.5', mass_kg=37.6, radius_m=0.464, width_m=0.318,
             pressure_ref_kpa=276.0, kt_ref_n_per_m=326_332.0, ct_ref_ns_per_m=3484.0,
             kt_slope_n_per_m_per_kpa=1166.0 * 326_332.0 / 406_520.0,
             ct_slope_ns_per_m_per_kpa=0.745 * 3484.0 / 637.6, nominal_load_n=12_000.0)

TYRES = {'feda': FEDA, 'hmmwv': HMMWV}


@dataclass(frozen=True)
class Soil(_Validated):
    """A soil profile: Bekker pressure-sinkage and Mohr-Coulomb strength parameters.

    Bekker: p = (kc/b + kphi) z^n with kc in N/m^(n+1) and kphi in N/m^(n+2). ``unit_weight``
    is the bulk unit weight gamma in N/m^3 (density = gamma/g).
    """

    name: str
    n: float                              # deformation exponent, dimensionless
    kc: float                             # cohesive modulus, N/m^(n+1)
    kphi: float                           # frictional modulus, N/m^(n+2)
    cohesion_pa: float                    # c
    friction_angle_deg: float             # phi
    unit_weight_n_per_m3: float           # gamma
    source: str = ''
    description: str = ''

    _BOUNDS = {
        'n': (0.0, 3.0, True, False),
        'kc': _nonneg(1e9),
        'kphi': _nonneg(1e10),
        'cohesion_pa': _nonneg(1e6),
        'friction_angle_deg': (0.0, 60.0, True, False),
        'unit_weight_n_per_m3': (1000.0, 30_000.0, False, False),
    }

    def __post_init__(self):
        super().__post_init__()
        if self.kc == 0.0 and self.kphi == 0.0:
            raise ParameterError(f'Soil {self.name!r}: kc and kphi are both 0; '
                                 'expected kc/b + kphi > 0')

    @property
    def density_kg_per_m3(self):
        """Bulk density rho = gamma / g."""
        return self.unit_weight_n_per_m3 / GRAVITY

    def modulus(self, width_m):
        """Bekker's combined modulus k = kc/b + kphi for a contact of width b (N/m^(n+2))."""
        return self.kc / width_m + self.kphi


@dataclass(frozen=True)
class ModelElements(_Validated):
    """The lumped elements of the three-mass tyre-soil model (Emam et al. 2011, Fig. 5).

    Wheel mass Mw on the tyre (Kt, Ct), on the soil mass Ms, joined by (Ks, Cs) to the
    sub-soil mass Mss, which rests on rigid ground through Kss (the paper names no sub-soil
    damper; ``css`` is available and defaults to 0).
    """

    mw: float                             # kg
    kt: float                             # N/m
    ct: float                             # N s/m
    ms: float                             # kg
    ks: float                             # N/m
    cs: float                             # N s/m
    mss: float                            # kg
    kss: float                            # N/m
    css: float = 0.0                      # N s/m

    _BOUNDS = {
        'mw': _pos(1e5), 'kt': _pos(1e10), 'ct': _nonneg(1e8),
        'ms': _pos(1e6), 'ks': _pos(1e14), 'cs': _nonneg(1e8),
        'mss': _pos(1e7), 'kss': _pos(1e14), 'css': _nonneg(1e8),
    }

    @property
    def soil_stiffness(self):
        """Series (effective) soil stiffness 1/(1/Ks + 1/Kss) in N/m: load over static sinkage."""
        return 1.0 / (1.0 / self.ks + 1.0 / self.kss)

    def replace(self, **changes):
        """Return a copy with some elements changed (validated again)."""
        values = self.as_dict()
        values.update(changes)
        return ModelElements(**values)

    def units(self):
        """Map each field to its SI unit (for documentation and JSON output)."""
        unit = {'m': 'kg', 'k': 'N/m', 'c': 'N*s/m'}
        return {f.name: unit[f.name[0]] for f in fields(self)}
