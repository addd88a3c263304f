"""Mobility-optimal tyre pressure: the least-cost setpoint within the tyre and soil limits.

ROS-free physics and decision (issue 17). Every formula below names its source; every number
that is not from a source is marked [assumption].

Resistance R(p) of one wheel at inflation pressure p under load F (N, kPa, m):

* **Patch and sinkage**: the identification of ``core.soil.identify`` (the chain the
  ``pressure`` plant uses): tyre deflection delta = F / Kt(p), contact length
  l = 2 sqrt(2 R0 delta - delta^2), area A = b l, Bekker sinkage z = (F / (A k))^(1/n),
  k = kc/b + kphi (Bekker 1960; doc/model.md §3). Vectorised here; checked against
  ``identify`` by the tests.
* **Compaction resistance** of the rut (Bekker 1956/1960, as given by Wong, *Theory of
  Ground Vehicles*, ch. 2): Rc = b k z^(n+1) / (n+1), the work of the ground pressure
  p = k z^n over the sinkage, per unit travel, for a patch of width b.
* **Tyre flexing (hysteresis) loss**: Schuring's pressure dependence of the rolling
  resistance, RR proportional to (p/p0)^-0.4 (Schuring 1980, quoted in TRB Special Report
  286, 2006: "between 24 and 36 psi each psi lost adds 1.4 %"), with the coefficient linear
  in load (equilibrium RR linear in load, Tire Sci. Technol. 6(3):163, 1978):
  Rf = f0 F (p/p0)^alpha (F/F0)^beta, alpha = -0.4, beta = 0. The FEDA values are
  [assumptions]: f0 = 0.010 at p0 = 276 kPa, F0 = 16 929 N (truck radials on a hard
  surface are commonly quoted at 0.004-0.008 [not verified]; an off-road tread is
  higher). Range: the rule was measured at 165-250 kPa on passenger tyres; its use at
  100-700 kPa on the FEDA is an extrapolation [assumption]. On soft soil a flexible tyre's
  flexing loss is taken equal to its hard-surface loss at the same pressure and load
  (Wong's flexible-tyre decomposition, total = compaction + flexing) [assumption].
  Total R = Rc + Rf. Whether the optimum is interior or at a limit follows from these two
  terms: Rc falls and Rf rises as the pressure falls; on soft soils Rc dominates and the
  optimum is at the lowest pressure the limits allow; on firm ground and roads Rf
  dominates and the optimum is at the highest.
* **Traction** (reported, not optimised): Janosi-Hanamoto shear
  tau = (c + sigma tan phi)(1 - exp(-j/K)) integrated over a flat patch of length l with
  uniform pressure at slip s (Wong, ch. 2 [textbook form, not re-verified]): H = (A c + F tan phi)
  [1 - K/(s l) (1 - exp(-s l / K))]; net drawbar pull DP = H - R; tractive efficiency
  TE = DP/H (1 - s). Shear deformation modulus K = 0.025 m for every soil [assumption:
  Wong's measured K are of order 1-2.5 cm for sands and loams; the library has none].

Limits (the admissible pressure interval):

* the CTIS range (``core.plant.Ctis``: 100-700 kPa [assumption]) and the tyre model's own
  validity range;
* a **maximum tyre deflection** delta <= r h, h the section height (FEDA 335/65R22.5:
  h = 0.65 x 335 mm = 217.75 mm, from the size designation), r = 0.35 [assumption: no
  published limit for the FEDA was found];
* a **speed-dependent minimum pressure** p_min(v, F) in the style of military CTIS presets
  (TM 9-2320-364-10, Table 2-7, front wheels: highway 65, cross-country 34,
  mud-sand-snow 20, emergency 15 psi; above a setting's maximum speed the CTIS re-inflates
  to the next setting). For the FEDA [assumption]: highway is the tyre's rated pressure
  for the load (276 kPa at 16 929 N, Project Chrono FEDA data) and the other settings keep
  the TM's ratios to highway (34/65, 20/65, 15/65); maximum speeds 8 / 16 / 48 km/h
  (emergency / mud-sand-snow / cross-country) and 105 km/h highway [assumption: the TM's
  speed table was not found]. Load scaling: the rated pressure for a load follows the
  FEDA's rated loads (16 929 / 21 674 / 24 046 / 29 912 N at 276 / 414 / 483 / 655 kPa,
  Project Chrono), fitted as F proportional to p^m, m = 0.657 (the Tire and Rim
  Association load formula uses 0.585 [not verified]); every preset scales with
  (F / F_ref)^(1/m);
* a **soil-compaction limit** (optional, off by default): SoilFlex's peak stress at the
  tyre-soil interface (Keller 2005, Soil Till. Res.; as implemented in the R package
  soilphysics, ``stressTraffic``) sigma_max = 34.4 + 1.13 p + 0.72 F - 33.4 ln(p / p_rec)
  (kPa, kN; p_rec the recommended pressure for the load, here the rated pressure) must not
  exceed an allowable stress. Fitted on agricultural tyres at 11-33 kN and 60-150 kPa;
  beyond that an extrapolation [assumption]. sigma_max rises with p above 33.4/1.13 =
  29.6 kPa, so the limit is an upper bound on p.

The optimiser (:func:`optimise`) minimises R(p) on the admissible interval: a vectorised
grid (``grid_points``) locates the best cell, ``scipy.optimize.minimize_scalar``
(bounded Brent) refines inside it, and the interval's ends are compared exactly, so a
minimum at a limit is returned *at* the limit. It reports the binding constraint, R at the
current and the optimal pressure, the saving, whether the optimum is interior, and whether
it relies on the tyre stiffness outside its data (``core/tyre_model.py``).
"""

from dataclasses import asdict, dataclass, field, replace
import math

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .errors import ParameterError
from .params import check, FEDA_PRESSURES_KPA, Soil, Tyre
from .plant import Ctis
from .soil import contact_length
from .tyre_model import (AirSpringStiffness, FEDA_AIR_SPRING, FEDA_AIR_SPRING_TYRE,
                         invert_table_stiffness, table_stiffness)

#: FEDA 335/65R22.5 section height h = aspect ratio x section width (size designation), m.
FEDA_SECTION_HEIGHT_M = 0.65 * 0.335

#: FEDA rated (nominal) loads at the table pressures (Project Chrono FEDA tyre data), N.
FEDA_RATED_LOADS_N = (16_929.0, 21_674.0, 24_046.0, 29_912.0)

#: Ratios of the CTIS settings to highway, TM 9-2320-364-10 Table 2-7, front wheels (psi).
TM_FRONT_PSI = {'emergency': 15.0, 'mud_sand_snow': 20.0, 'cross_country': 34.0,
                'highway': 65.0}


def _fit_load_exponent(pressures=FEDA_PRESSURES_KPA, loads=FEDA_RATED_LOADS_N):
    """Exponent m of F proportional to p^m, least squares in log space."""
    return float(np.polyfit(np.log(pressures), np.log(loads), 1)[0])


#: m fitted to the FEDA rated loads (0.657).
FEDA_LOAD_EXPONENT = _fit_load_exponent()


@dataclass(frozen=True)
class LoadRating:
    """Rated pressure for a load: p_rated(F) = pressure_ref (F / load_ref)^(1/exponent).

    Defaults: the FEDA rated loads (Project Chrono), fitted exponent m = 0.657.
    """

    pressure_ref_kpa: float = 276.0
    load_ref_n: float = 16_929.0
    exponent: float = FEDA_LOAD_EXPONENT

    def __post_init__(self):
        check('LoadRating', 'pressure_ref_kpa', self.pressure_ref_kpa, 0.0, 2000.0,
              low_open=True)
        check('LoadRating', 'load_ref_n', self.load_ref_n, 0.0, 1e7, low_open=True)
        check('LoadRating', 'exponent', self.exponent, 0.05, 5.0)

    def scale(self, load_n):
        """Pressure factor of a load relative to the reference load, (F/F_ref)^(1/m)."""
        return (load_n / self.load_ref_n) ** (1.0 / self.exponent)

    def pressure_kpa(self, load_n):
        """The rated (recommended) pressure for a load, kPa."""
        return self.pressure_ref_kpa * self.scale(load_n)


@dataclass(frozen=True)
class Preset:
    """One CTIS setting: its pressure at the reference load and its maximum speed."""

    name: str
    pressure_kpa: float
    max_speed_kmh: float

    def __post_init__(self):
        check(f'Preset {self.name!r}', 'pressure_kpa', self.pressure_kpa, 0.0, 2000.0,
              low_open=True)
        check(f'Preset {self.name!r}', 'max_speed_kmh', self.max_speed_kmh, 0.0, 500.0,
              low_open=True)


def _feda_presets(highway_kpa=276.0):
    speeds = {'emergency': 8.0, 'mud_sand_snow': 16.0, 'cross_country': 48.0,
              'highway': 105.0}                                  # [assumption]
    return tuple(Preset(name, highway_kpa * psi / TM_FRONT_PSI['highway'], speeds[name])
                 for name, psi in TM_FRONT_PSI.items())


#: FEDA presets at 16 929 N: 63.7 / 84.9 / 144.4 / 276 kPa up to 8 / 16 / 48 / 105 km/h.
FEDA_PRESETS = _feda_presets()


@dataclass(frozen=True)
class SpeedTable:
    """The speed-dependent minimum pressure p_min(v, F) of CTIS presets.

    ``presets`` in order of increasing maximum speed, with strictly increasing pressures
    (a faster setting never allows a lower pressure); otherwise :class:`ParameterError`.
    p_min(v, F) is the pressure of the slowest preset whose maximum speed is >= v, scaled
    by the load (:class:`LoadRating`); a speed above every preset's maximum is unreachable.
    """

    presets: tuple = FEDA_PRESETS
    rating: LoadRating = field(default_factory=LoadRating)

    def __post_init__(self):
        presets = tuple(self.presets)
        if not presets:
            raise ParameterError('SpeedTable.presets is empty; expected at least one preset')
        for p in presets:
            if not isinstance(p, Preset):
                raise ParameterError(f'SpeedTable.presets: {p!r} is not a Preset')
        for a, b in zip(presets, presets[1:]):
            if b.max_speed_kmh <= a.max_speed_kmh:
                raise ParameterError(
                    f'SpeedTable is not monotone: preset {b.name!r} max_speed_kmh = '
                    f'{b.max_speed_kmh:g} must exceed {a.name!r} max_speed_kmh = '
                    f'{a.max_speed_kmh:g} (order presets by increasing speed)')
            if b.pressure_kpa <= a.pressure_kpa:
                raise ParameterError(
                    f'SpeedTable is not monotone: preset {b.name!r} pressure_kpa = '
                    f'{b.pressure_kpa:g} must exceed {a.name!r} pressure_kpa = '
                    f'{a.pressure_kpa:g} (a faster setting needs a higher pressure)')
        object.__setattr__(self, 'presets', presets)

    @property
    def max_speed_kmh(self):
        """The highest speed any preset allows."""
        return self.presets[-1].max_speed_kmh

    def _speed(self, speed_kmh):
        v = check('SpeedTable', 'speed_kmh', speed_kmh, 0.0, None)
        if v > self.max_speed_kmh:
            raise ParameterError(
                f'SpeedTable.speed_kmh = {v:g} is unreachable: above the fastest preset '
                f'{self.presets[-1].name!r} (max_speed_kmh = {self.max_speed_kmh:g})')
        return v

    def preset_for_speed(self, speed_kmh):
        """The slowest preset allowed at a speed (km/h)."""
        v = self._speed(speed_kmh)
        return next(p for p in self.presets if p.max_speed_kmh >= v)

    def min_pressure_kpa(self, speed_kmh, load_n):
        """p_min(v, F) in kPa."""
        load = check('SpeedTable', 'load_n', load_n, 0.0, 1e7, low_open=True)
        return self.preset_for_speed(speed_kmh).pressure_kpa * self.rating.scale(load)

    def max_safe_speed_kmh(self, pressure_kpa, load_n):
        """The advisory: the highest speed at which ``pressure_kpa`` is >= p_min(v, F).

        Returns (speed km/h, preset name); (0.0, None) when the pressure is below every
        preset (the tyre must be inflated before moving).
        """
        p = check('SpeedTable', 'pressure_kpa', pressure_kpa, 0.0, None)
        scale = self.rating.scale(check('SpeedTable', 'load_n', load_n, 0.0, 1e7,
                                        low_open=True))
        best = (0.0, None)
        for preset in self.presets:
            if preset.pressure_kpa * scale <= p * (1.0 + 1e-12):
                best = (preset.max_speed_kmh, preset.name)
        return best


@dataclass(frozen=True)
class FlexingLoss:
    """Tyre flexing loss Rf = f0 F (p/p0)^alpha (F/F0)^beta (Schuring's form; see module).

    ``coefficient`` f0 [assumption 0.010], ``pressure_exponent`` alpha (Schuring: -0.4),
    ``load_exponent`` beta [assumption 0: coefficient independent of load].
    """

    coefficient: float = 0.010
    pressure_exponent: float = -0.4
    load_exponent: float = 0.0
    reference_pressure_kpa: float = 276.0
    reference_load_n: float = 16_929.0

    def __post_init__(self):
        check('FlexingLoss', 'coefficient', self.coefficient, 0.0, 1.0)
        check('FlexingLoss', 'pressure_exponent', self.pressure_exponent, -3.0, 0.0)
        check('FlexingLoss', 'load_exponent', self.load_exponent, -1.0, 1.0)
        check('FlexingLoss', 'reference_pressure_kpa', self.reference_pressure_kpa, 0.0,
              2000.0, low_open=True)
        check('FlexingLoss', 'reference_load_n', self.reference_load_n, 0.0, 1e7,
              low_open=True)

    def force_n(self, pressure_kpa, load_n):
        """Rf in N (scalar or array pressure)."""
        return (self.coefficient * load_n
                * (np.asarray(pressure_kpa, dtype=float) / self.reference_pressure_kpa)
                ** self.pressure_exponent
                * (load_n / self.reference_load_n) ** self.load_exponent)


@dataclass(frozen=True)
class Traction:
    """Janosi-Hanamoto traction of a flat patch: shear modulus K (m) and the slip reported."""

    shear_modulus_m: float = 0.025
    slip: float = 0.2

    def __post_init__(self):
        check('Traction', 'shear_modulus_m', self.shear_modulus_m, 0.0, 1.0, low_open=True)
        check('Traction', 'slip', self.slip, 0.0, 1.0, low_open=True)

    def gross_n(self, soil: Soil, area_m2, length_m, load_n):
        """H = (A c + F tan phi) [1 - K/(s l) (1 - exp(-s l/K))] in N."""
        s, k = self.slip, self.shear_modulus_m
        length = np.asarray(length_m, dtype=float)
        shear = 1.0 - k / (s * length) * (1.0 - np.exp(-s * length / k))
        return (np.asarray(area_m2) * soil.cohesion_pa
                + load_n * math.tan(math.radians(soil.friction_angle_deg))) * shear


@dataclass(frozen=True)
class Limits:
    """The admissible pressures: CTIS range, deflection, speed table, compaction.

    ``max_stress_kpa`` = inf disables the SoilFlex compaction limit (the default: the
    allowable stress is a property of the soil and its moisture the library does not hold).
    """

    ctis: Ctis = field(default_factory=Ctis)
    speed_table: SpeedTable = field(default_factory=SpeedTable)
    section_height_m: float = FEDA_SECTION_HEIGHT_M
    max_deflection_ratio: float = 0.35
    max_stress_kpa: float = math.inf

    def __post_init__(self):
        check('Limits', 'section_height_m', self.section_height_m, 0.0, 2.0, low_open=True)
        check('Limits', 'max_deflection_ratio', self.max_deflection_ratio, 0.0, 1.0,
              low_open=True)
        if not (isinstance(self.max_stress_kpa, (int, float))
                and not isinstance(self.max_stress_kpa, bool)
                and (self.max_stress_kpa == math.inf or math.isfinite(self.max_stress_kpa))
                and self.max_stress_kpa > 0.0):
            raise ParameterError(f'Limits.max_stress_kpa = {self.max_stress_kpa!r}; expected '
                                 '0 < max_stress_kpa (inf: no compaction limit)')

    @property
    def max_deflection_m(self):
        """r h, m."""
        return self.max_deflection_ratio * self.section_height_m


def soilflex_peak_stress_kpa(pressure_kpa, load_n, recommended_kpa):
    """SoilFlex sigma_max = 34.4 + 1.13 p + 0.72 F[kN] - 33.4 ln(p / p_rec), kPa."""
    p = np.asarray(pressure_kpa, dtype=float)
    return 34.4 + 1.13 * p + 0.72 * load_n / 1000.0 - 33.4 * np.log(p / recommended_kpa)


@dataclass(frozen=True)
class MobilityModel:
    """Everything the decision uses besides the soil, the load and the speed.

    ``tyre``: the tyre the patch is computed with (default: the FEDA with the carcass +
    air-spring stiffness, ``core/tyre_model.py``); ``stiffness``: the fitted form and its
    data range (for the extrapolation flag; None: the tyre's table range).
    """

    tyre: Tyre = FEDA_AIR_SPRING_TYRE
    stiffness: AirSpringStiffness = FEDA_AIR_SPRING
    flexing: FlexingLoss = field(default_factory=FlexingLoss)
    traction: Traction = field(default_factory=Traction)
    limits: Limits = field(default_factory=Limits)
    rating: LoadRating = field(default_factory=LoadRating)
    grid_points: int = 121
    xatol_kpa: float = 1e-4

    def __post_init__(self):
        if not isinstance(self.grid_points, int) or self.grid_points < 3:
            raise ParameterError(f'MobilityModel.grid_points = {self.grid_points!r}; '
                                 'expected an integer >= 3')
        check('MobilityModel', 'xatol_kpa', self.xatol_kpa, 0.0, 1.0, low_open=True)
        if np.any(np.diff(self.tyre.kt_table_n_per_m) <= 0.0):
            raise ParameterError(f'MobilityModel.tyre {self.tyre.name!r}: Kt(p) must increase '
                                 'with pressure')

    # -- physics ------------------------------------------------------------------------
    def data_range_kpa(self):
        """Pressures inside the tyre stiffness data."""
        if self.stiffness is not None:
            return self.stiffness.data_min_kpa, self.stiffness.data_max_kpa
        return self.tyre.pressure_table_kpa[0], self.tyre.pressure_table_kpa[-1]

    def curve(self, soil: Soil, load_n, pressure_kpa):
        """R(p) and its parts at the pressures given (arrays, SI, pressure in kPa)."""
        tyre = self.tyre
        p = np.atleast_1d(np.asarray(pressure_kpa, dtype=float))
        kt = table_stiffness(tyre, p)
        deflection = load_n / kt
        length = contact_length(tyre.radius_m, deflection)
        area = tyre.width_m * length
        k = soil.modulus(tyre.width_m)
        n = soil.n
        sinkage = (load_n / (area * k)) ** (1.0 / n)
        compaction = tyre.width_m * k * sinkage ** (n + 1.0) / (n + 1.0)
        flexing = self.flexing.force_n(p, load_n)
        total = compaction + flexing
        gross = self.traction.gross_n(soil, area, length, load_n)
        lo, hi = self.data_range_kpa()
        return {
            'pressure_kPa': p, 'stiffness_N_per_m': kt, 'deflection_m': deflection,
            'contact_length_m': length, 'contact_area_m2': area, 'sinkage_m': sinkage,
            'ground_pressure_kPa': load_n / area / 1000.0,
            'compaction_resistance_N': compaction, 'flexing_resistance_N': flexing,
            'total_resistance_N': total,
            'soilflex_peak_stress_kPa': soilflex_peak_stress_kpa(
                p, load_n, self.rating.pressure_kpa(load_n)),
            'gross_traction_N': gross, 'drawbar_pull_N': gross - total,
            'stiffness_in_data': (p >= lo - 1e-9) & (p <= hi + 1e-9),
        }

    def _kernels(self, soil, load_n):
        """Fast R(p) for the decision: (vectorised grid function, pure-Python scalar
        function), the same formulas as :meth:`curve` (checked by the tests)."""
        tyre, fl = self.tyre, self.flexing
        ps, ks = tyre.pressure_table_kpa, tyre.kt_table_n_per_m
        r0, b = tyre.radius_m, tyre.width_m
        k = soil.modulus(b)
        inv_n = 1.0 / soil.n
        n1 = soil.n + 1.0
        c_comp = b * k / n1
        c_sink = load_n / (b * k)
        c_flex = fl.coefficient * load_n * (load_n / fl.reference_load_n) ** fl.load_exponent
        p_ref, alpha = fl.reference_pressure_kpa, fl.pressure_exponent
        segments = [(ps[i], ks[i], (ks[i + 1] - ks[i]) / (ps[i + 1] - ps[i]))
                    for i in range(len(ps) - 1)]
        breaks = ps[1:-1]
        affine = len(segments) == 1 or all(
            abs(s[2] - segments[0][2]) <= 1e-9 * abs(segments[0][2]) for s in segments)

        def scalar(p):
            i = 0
            if not affine:
                for bp in breaks:
                    if p > bp:
                        i += 1
            p0, k0, slope = segments[i]
            d = min(max(load_n / (k0 + slope * (p - p0)), 0.0), r0)
            z = (c_sink / (2.0 * math.sqrt(2.0 * r0 * d - d * d))) ** inv_n
            return c_comp * z ** n1 + c_flex * (p / p_ref) ** alpha

        def vector(p):
            if affine:
                p0, k0, slope = segments[0]
                kt = k0 + slope * (p - p0)
            else:
                kt = table_stiffness(tyre, p)
            d = np.clip(load_n / kt, 0.0, r0)
            z = (c_sink / (2.0 * np.sqrt(2.0 * r0 * d - d * d))) ** inv_n
            return c_comp * z ** n1 + c_flex * (p / p_ref) ** alpha
        return vector, scalar

    # -- limits -------------------------------------------------------------------------
    def deflection_limit_kpa(self, load_n):
        """Lowest pressure with F / Kt(p) <= r h."""
        return invert_table_stiffness(self.tyre, load_n / self.limits.max_deflection_m)

    def stress_limit_kpa(self, load_n):
        """Highest pressure with SoilFlex sigma_max <= the allowable stress (inf if off).

        sigma_max increases with p above 29.6 kPa; below the allowable stress everywhere in
        the CTIS range the limit is the CTIS maximum; above it at the lowest pressure the
        limit is unreachable (returns the pressure where sigma_max is least, 29.6 kPa)."""
        allow = self.limits.max_stress_kpa
        if allow == math.inf:
            return math.inf
        p_rec = self.rating.pressure_kpa(load_n)

        def excess(p):
            return float(soilflex_peak_stress_kpa(p, load_n, p_rec)) - allow
        p_least = 33.4 / 1.13
        top = max(self.tyre.pressure_max_kpa, self.limits.ctis.pressure_max_kpa)
        if excess(top) <= 0.0:
            return math.inf
        if excess(p_least) > 0.0:
            return p_least
        return brentq(excess, p_least, top, xtol=1e-9)

    def bounds(self, load_n, speed_kmh):
        """(lower, upper) candidate bounds as lists of (pressure kPa, constraint name)."""
        lim = self.limits
        lower = [(lim.ctis.pressure_min_kpa, 'ctis_min'),
                 (self.tyre.pressure_min_kpa, 'tyre_model_min'),
                 (lim.speed_table.min_pressure_kpa(speed_kmh, load_n), 'speed_min_pressure'),
                 (self.deflection_limit_kpa(load_n), 'max_deflection')]
        upper = [(lim.ctis.pressure_max_kpa, 'ctis_max'),
                 (self.tyre.pressure_max_kpa, 'tyre_model_max')]
        stress = self.stress_limit_kpa(load_n)
        if stress != math.inf:
            upper.append((stress, 'max_soil_stress'))
        return lower, upper

    def as_dict(self):
        """Every parameter of the model (JSON-ready)."""
        tyre = self.tyre.as_dict()
        tyre['kt_table_n_per_m'] = list(tyre['kt_table_n_per_m'])
        tyre['pressure_table_kpa'] = list(tyre['pressure_table_kpa'])
        tyre['ct_table_ns_per_m'] = list(tyre['ct_table_ns_per_m'])
        lim = self.limits
        return {
            'tyre': tyre,
            'stiffness_model': None if self.stiffness is None else self.stiffness.as_dict(),
            'flexing_loss': {'form': 'Rf = f0 F (p/p0)^alpha (F/F0)^beta (Schuring)',
                             **asdict(self.flexing)},
            'traction': {'form': 'Janosi-Hanamoto, flat patch', **asdict(self.traction)},
            'limits': {
                'ctis': asdict(lim.ctis),
                'section_height_m': lim.section_height_m,
                'max_deflection_ratio': lim.max_deflection_ratio,
                'max_deflection_m': lim.max_deflection_m,
                'max_soil_stress_kPa': None if lim.max_stress_kpa == math.inf
                else lim.max_stress_kpa,
                'speed_table': {
                    'presets_at_reference_load': [asdict(p) for p in lim.speed_table.presets],
                    'rating': asdict(lim.speed_table.rating)},
            },
            'load_rating': asdict(self.rating),
            'grid_points': self.grid_points, 'xatol_kPa': self.xatol_kpa,
        }


def bekker_soil(k, n, template: Soil):
    """The soil of a Bekker estimate: ``template`` (its strength: c, phi, gamma, used by the
    traction report only) with kc = 0, kphi = k and n, so that soil.modulus(b) = k for any
    width b (k as estimated for the tyre's width, ``estimate/bekker_k``)."""
    return replace(template, name=template.name + '_estimate', n=n, kc=0.0, kphi=k,
                   source='Bekker k, n estimate', description=template.description)


def _interval(lower, upper, load_n, speed_kmh, owner='optimise'):
    """(lo, lo_name, hi, hi_name) of the candidate bounds; ParameterError if lo > hi."""
    lo, lo_name = max(lower, key=lambda c: c[0])   # ties: the first listed (hardware)
    hi, hi_name = min(upper, key=lambda c: c[0])
    if lo > hi:
        raise ParameterError(
            f'{owner}: the limits leave no admissible pressure: {lo_name} requires >= '
            f'{lo:.1f} kPa but {hi_name} allows <= {hi:.1f} kPa (load_n = {load_n:g}, '
            f'speed_kmh = {speed_kmh:g})')
    return lo, lo_name, hi, hi_name


def admissible_interval(model: MobilityModel, load_n, speed_kmh):
    """The admissible pressures at a load and speed, without a soil:
    (lo kPa, its constraint, hi kPa, its constraint).

    The same bounds as :func:`optimise` (the planner clamps its hold into them before any
    soil estimate); ParameterError when the limits cross (naming both) or for a bad load or
    speed."""
    load_n = check('admissible_interval', 'load_n', load_n, 0.0, 1e7, low_open=True)
    speed_kmh = check('admissible_interval', 'speed_kmh', speed_kmh, 0.0, None)
    lower, upper = model.bounds(load_n, speed_kmh)
    return _interval(lower, upper, load_n, speed_kmh, 'admissible_interval')


def check_reachable(model: MobilityModel, load_n):
    """Raise ParameterError unless every preset speed of the table leaves an admissible
    pressure at ``load_n`` (an unreachable limit: e.g. a compaction limit below p_min)."""
    for preset in model.limits.speed_table.presets:
        admissible_interval(model, load_n, preset.max_speed_kmh)


@dataclass(frozen=True)
class LimitChange:
    """One safety limit compared between two :class:`Limits`: ``tightened`` when the new
    value admits no pressure the old one refused (at any load and speed)."""

    name: str
    old: object
    new: object
    tightened: bool

    def text(self):
        """'name old -> new (tightened|loosened)', numbers to 6 significant digits."""
        def fmt(v):
            return f'{v:.6g}' if isinstance(v, float) else str(v)
        return (f'{self.name} {fmt(self.old)} -> {fmt(self.new)} '
                f'({"tightened" if self.tightened else "loosened"})')


def _table_text(table: SpeedTable):
    return '[' + ', '.join(f'{p.name} {p.pressure_kpa:g} kPa <= {p.max_speed_kmh:g} km/h'
                           for p in table.presets) + ']'


def speed_table_tightened(old: SpeedTable, new: SpeedTable):
    """True when ``new`` requires at least ``old``'s pressure at every speed (and load) and
    allows no speed ``old`` refused: p_min_new(v) >= p_min_old(v) wherever ``new`` is
    defined, and new.max_speed_kmh <= old.max_speed_kmh (a speed above the table is
    unreachable, the tightest answer). Both are step functions constant on (s_i-1, s_i], so
    the comparison at 0, at every breakpoint of either table and between them is exact.
    Tables with different load ratings are compared at the reference load of each rating
    and by the exponent [both must match, else the change counts as loosening]."""
    if new.max_speed_kmh > old.max_speed_kmh or new.rating != old.rating:
        return False
    breaks = sorted({0.0} | {p.max_speed_kmh for p in old.presets + new.presets
                             if p.max_speed_kmh <= new.max_speed_kmh})
    speeds = breaks + [0.5 * (a + b) for a, b in zip(breaks, breaks[1:])]
    ref = old.rating.load_ref_n
    return all(new.min_pressure_kpa(v, ref) >= old.min_pressure_kpa(v, ref) for v in speeds)


def compare_limits(old: Limits, new: Limits):
    """The safety limits that differ between ``old`` and ``new``, as :class:`LimitChange`.

    Compared: the CTIS range (a lower minimum or a higher maximum loosens), the maximum
    deflection r h (larger loosens), the compaction limit (larger, or off = inf, loosens)
    and the speed table (:func:`speed_table_tightened`). A limit change is a tightening
    when the admissible pressures of the new limits are a subset of the old ones'."""
    changes = []

    def add(name, a, b, tightened):
        if a != b:
            changes.append(LimitChange(name, a, b, bool(tightened)))
    add('ctis_min_kpa', old.ctis.pressure_min_kpa, new.ctis.pressure_min_kpa,
        new.ctis.pressure_min_kpa >= old.ctis.pressure_min_kpa)
    add('ctis_max_kpa', old.ctis.pressure_max_kpa, new.ctis.pressure_max_kpa,
        new.ctis.pressure_max_kpa <= old.ctis.pressure_max_kpa)
    add('max_deflection_m', old.max_deflection_m, new.max_deflection_m,
        new.max_deflection_m <= old.max_deflection_m)
    add('max_stress_kpa', old.max_stress_kpa, new.max_stress_kpa,
        new.max_stress_kpa <= old.max_stress_kpa)
    if old.speed_table != new.speed_table:
        changes.append(LimitChange('speed_table', _table_text(old.speed_table),
                                   _table_text(new.speed_table),
                                   speed_table_tightened(old.speed_table, new.speed_table)))
    return changes


@dataclass(frozen=True)
class Decision:
    """The result of :func:`optimise` (pressures kPa, forces N, speeds km/h)."""

    optimal_pressure_kpa: float
    binding_constraint: str          # a constraint name, or 'none' (interior optimum)
    interior: bool
    lower_bound_kpa: float
    upper_bound_kpa: float
    lower_constraint: str
    upper_constraint: str
    resistance_optimal_n: float
    compaction_optimal_n: float
    flexing_optimal_n: float
    current_pressure_kpa: float      # nan if none given
    resistance_current_n: float      # nan if none given or outside the tyre model's range
    saving_n: float
    saving_fraction: float
    current_admissible: bool
    max_safe_speed_current_kmh: float
    max_safe_speed_optimal_kmh: float
    stiffness_extrapolated: bool     # the optimum lies outside the tyre stiffness data
    sinkage_optimal_m: float
    sinkage_exceeds_radius: bool     # z >= R0 at the optimum: the wheel cannot pass
    deflection_optimal_m: float
    ground_pressure_optimal_kpa: float
    soil_stress_optimal_kpa: float
    drawbar_pull_optimal_n: float
    speed_kmh: float
    load_n: float
    constraints: dict               # every candidate bound: name -> pressure kPa

    def as_dict(self):
        """Plain dict (JSON-ready)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def optimise(soil: Soil, load_n, speed_kmh, current_pressure_kpa=None,
             model: MobilityModel = None, grid=None):
    """The pressure minimising R(p) = Rc + Rf within the limits; returns a :class:`Decision`.

    Raises :class:`ParameterError` for a non-finite or negative speed, a non-positive load,
    a speed above every preset, and limits that leave no admissible pressure (the message
    names the two constraints that cross and their values).
    """
    model = MobilityModel() if model is None else model
    if not isinstance(soil, Soil):
        raise ParameterError(f'optimise: soil must be a Soil, got {type(soil).__name__}')
    load_n = check('optimise', 'load_n', load_n, 0.0, 1e7, low_open=True)
    speed_kmh = check('optimise', 'speed_kmh', speed_kmh, 0.0, None)
    if current_pressure_kpa is not None:
        current_pressure_kpa = check('optimise', 'current_pressure_kpa',
                                     current_pressure_kpa, 0.0, None, low_open=True)
    lower, upper = model.bounds(load_n, speed_kmh)
    lo, lo_name, hi, hi_name = _interval(lower, upper, load_n, speed_kmh)
    vector, resistance = model._kernels(soil, load_n)
    if hi - lo <= model.xatol_kpa:
        p_opt = lo
    else:
        ps = np.linspace(lo, hi, model.grid_points) if grid is None else grid
        r = vector(ps)
        i = int(np.argmin(r))
        a, b = ps[max(i - 1, 0)], ps[min(i + 1, ps.size - 1)]
        res = minimize_scalar(resistance, bounds=(a, b), method='bounded',
                              options={'xatol': model.xatol_kpa})
        best_p, best_r = float(res.x), float(res.fun)
        for end in (lo, hi):
            r_end = resistance(end)
            if r_end <= best_r:
                best_p, best_r = end, r_end
        p_opt = best_p
    tol = 10.0 * model.xatol_kpa
    if abs(p_opt - lo) <= tol:
        p_opt, binding = lo, lo_name
    elif abs(p_opt - hi) <= tol:
        p_opt, binding = hi, hi_name
    else:
        binding = 'none'
    at = model.curve(soil, load_n, [p_opt])
    r_opt = float(at['total_resistance_N'][0])
    r_cur = saving = fraction = math.nan
    admissible = False
    table = model.limits.speed_table
    v_cur = math.nan
    if current_pressure_kpa is not None:
        admissible = lo - tol <= current_pressure_kpa <= hi + tol
        v_cur = table.max_safe_speed_kmh(current_pressure_kpa, load_n)[0]
        if model.tyre.pressure_min_kpa <= current_pressure_kpa <= model.tyre.pressure_max_kpa:
            r_cur = resistance(current_pressure_kpa)
            saving = r_cur - r_opt
            fraction = saving / r_cur
    lo_data, hi_data = model.data_range_kpa()
    constraints = {name: float(p) for p, name in lower + upper}
    return Decision(
        optimal_pressure_kpa=float(p_opt), binding_constraint=binding,
        interior=binding == 'none', lower_bound_kpa=float(lo), upper_bound_kpa=float(hi),
        lower_constraint=lo_name, upper_constraint=hi_name,
        resistance_optimal_n=r_opt,
        compaction_optimal_n=float(at['compaction_resistance_N'][0]),
        flexing_optimal_n=float(at['flexing_resistance_N'][0]),
        current_pressure_kpa=math.nan if current_pressure_kpa is None
        else float(current_pressure_kpa),
        resistance_current_n=float(r_cur), saving_n=float(saving),
        saving_fraction=float(fraction), current_admissible=bool(admissible),
        max_safe_speed_current_kmh=float(v_cur),
        max_safe_speed_optimal_kmh=float(table.max_safe_speed_kmh(p_opt, load_n)[0]),
        stiffness_extrapolated=not (lo_data - 1e-9 <= p_opt <= hi_data + 1e-9),
        sinkage_optimal_m=float(at['sinkage_m'][0]),
        sinkage_exceeds_radius=bool(at['sinkage_m'][0] >= model.tyre.radius_m),
        deflection_optimal_m=float(at['deflection_m'][0]),
        ground_pressure_optimal_kpa=float(at['ground_pressure_kPa'][0]),
        soil_stress_optimal_kpa=float(at['soilflex_peak_stress_kPa'][0]),
        drawbar_pull_optimal_n=float(at['drawbar_pull_N'][0]),
        speed_kmh=float(speed_kmh), load_n=float(load_n), constraints=constraints)


def optimum_interval(soil: Soil, load_n, speed_kmh, model: MobilityModel = None,
                     accuracy=0.10, n_points=201, k_points=9):
    """(lowest, highest) optimal pressure (kPa) over the Bekker laws that predict the steady
    sinkage within ``accuracy`` of ``soil``'s at every pressure of the CTIS range: the
    tolerance of a planner whose soil estimate is as accurate as stated.

    For each n the laws that meet the statement, |z(p; k, n) / z(p; k0, n0) - 1| <= accuracy
    over the CTIS range with z the planner's own chain (:meth:`MobilityModel.curve`: patch
    at p, then z = (q / k)^(1/n)), are an interval of ln k: ln z = (ln q - ln k) / n must
    stay within [ln(1 - accuracy), ln(1 + accuracy)] of the true ln z0 at every pressure.
    n is swept over 0.5-1.5 n0 (``n_points``), ln k over that interval (``k_points``), and
    :func:`optimise` is taken on each law. Near an interior optimum R(p) is flat, so the
    interval is wider in kPa than the accuracy in sinkage (dense sand at 15 km/h: 10 % of
    sinkage gives 138.9-172.1 kPa around 150.6 kPa)."""
    model = MobilityModel() if model is None else model
    check('optimum_interval', 'accuracy', accuracy, 0.0, 1.0, low_open=True, high_open=True)
    ctis = model.limits.ctis
    ps = np.linspace(ctis.pressure_min_kpa, ctis.pressure_max_kpa, 121)
    curve = model.curve(soil, load_n, ps)
    ln_z0 = np.log(curve['sinkage_m'])
    ln_q = np.log(curve['ground_pressure_kPa'] * 1e3)
    low, high = math.inf, -math.inf
    for n in np.linspace(0.5 * soil.n, 1.5 * soil.n, n_points):
        ln_k_max = np.min(ln_q - n * (ln_z0 + math.log(1.0 - accuracy)))
        ln_k_min = np.max(ln_q - n * (ln_z0 + math.log(1.0 + accuracy)))
        if ln_k_min > ln_k_max:
            continue
        for ln_k in np.linspace(ln_k_min, ln_k_max, k_points):
            p = optimise(bekker_soil(math.exp(ln_k), n, soil), load_n, speed_kmh, None,
                         model).optimal_pressure_kpa
            low, high = min(low, p), max(high, p)
    return low, high


def paper_law_pressure_kpa(soil: Soil, tyre: Tyre, load_n, ctis: Ctis = Ctis()):
    """Steady state of the paper's law e = delta - Zs = 0 on the pressure plant.

    The pressure plant's static state has delta = F / Kt(p) and Zs = Bekker z of that patch,
    so the law settles where F / Kt(p) = z(p) (clamped to the CTIS range when no root lies
    inside it). Used to compare the optimum with the paper's law.
    """
    lo = max(ctis.pressure_min_kpa, tyre.pressure_min_kpa)
    hi = min(ctis.pressure_max_kpa, tyre.pressure_max_kpa)

    def error(p):
        kt = float(table_stiffness(tyre, p)[0])
        d = load_n / kt
        area = tyre.width_m * float(contact_length(tyre.radius_m, d))
        return d - (load_n / (area * soil.modulus(tyre.width_m))) ** (1.0 / soil.n)
    e_lo, e_hi = error(lo), error(hi)
    if e_lo * e_hi > 0.0:
        # delta - z decreases with p (delta falls, z rises): both positive -> drive up.
        return hi if e_hi > 0.0 else lo
    return brentq(error, lo, hi, xtol=1e-9)
