"""The vehicle's shared air supply: one compressor, one air reserve, every tyre's CTIS valve.

ROS-free. The model (doc/vehicle.md, "Compressor"; every number sourced or [assumption]):

* **Air flow in a physical unit.** The compressor delivers a free-air flow Q (m^3/s of air
  at atmospheric pressure, "free air delivery", quoted in L/min). Air fed into a tyre of air
  volume V raises its pressure at dp/dt = p_atm Q / V (ideal gas, isothermal: the filling
  is slow, minutes, so the air keeps the tyre's temperature [assumption]; the tyre's volume
  taken constant over its pressure range [assumption]). :func:`rate_kpa_per_s` and
  :func:`flow_m3_per_s` convert.
* **Tyre air volume.** :func:`tyre_air_volume_m3`: a torus of elliptical section, width b
  and section height h (from the size designation, 335/65R22.5: b = 335 mm,
  h = 0.65 b), around the rim (22.5 in): V = 2 pi (r_rim + h/2) (pi/4) b h = 0.142 m^3
  for the FEDA tyre [assumption: the shape; no published air volume was found].
* **Flow** [assumption, sized from public CTIS data]: the USFS CTIS prototype inflated
  45 -> 75 psi in 4-5 min (about 0.77 kPa/s; doc/vehicle.md). Four FEDA tyres inflating
  together at that rate take 4 x 0.142 m^3 x 0.77 kPa/s / 101.325 kPa = 4.3e-3 m^3/s,
  so the default compressor delivers 260 L/min of free air: cross-country (144 kPa) to
  highway (276 kPa) on all four tyres in 2.9 min ("minutes").
* **Sharing.** The flow the CTIS gets is shared between the wheels inflating at the same
  time, equally in free air (each of two gets half), a wheel that needs less than its share
  leaving the rest to the others (:meth:`Compressor.allocate`).
* **The reserve and brake priority.** The reserve (the brake system's supply tank, volume
  V_r, gauge pressure p_r) is kept for the brakes: while p_r is below the threshold
  586 kPa (85 psi, TM 9-2320-364-10: no CTIS operation until the brake tanks hold 85 psi)
  no tyre is inflated and the whole flow charges the reserve. Above it the compressor's flow
  goes to the tyres first, the rest to the reserve, until the governor's cut-out 862 kPa
  (125 psi; US CDL manuals: cut-in about 100 psi, cut-out about 125 psi). The reserve feeds
  the brakes (and any other consumer, ``air_use_m3_per_s`` of :meth:`Compressor.step`),
  not the tyres [assumption]. dp_r/dt = p_atm (Q_in - Q_out) / V_r. Default V_r = 120 L
  [assumption]; with 260 L/min it charges 85 -> 100 psi in 34 s (the CDL manuals' test
  asks for at most 45 s).
* **Deflation** does not use the compressor: each tyre vents through its wheel valve at up
  to 2 kPa/s [assumption: no published figure; faster than inflation, as the public CTIS
  accounts say: 276 -> 144 kPa in 66 s].
* **The valve's lag.** Near its setpoint a tyre's pressure follows the CTIS's first-order
  lag (``core.plant.Ctis``, tau = 5 s); :func:`demand_kpa_per_s` is the rate the lag asks
  for, :func:`step_pressure` applies the rate the compressor grants.
"""

from dataclasses import dataclass
import math

from .errors import ParameterError
from .params import check

#: Standard atmosphere, kPa (ISO 2533).
P_ATM_KPA = 101.325
#: psi in kPa.
PSI_KPA = 6.894757
#: FEDA rim diameter, m (335/65R22.5: 22.5 in).
FEDA_RIM_DIAMETER_M = 22.5 * 0.0254


def tyre_air_volume_m3(width_m, section_height_m, rim_diameter_m):
    """Air volume of a tyre as a torus of elliptical section (see the module docstring)."""
    b = check('tyre_air_volume_m3', 'width_m', width_m, 0.0, 5.0, low_open=True)
    h = check('tyre_air_volume_m3', 'section_height_m', section_height_m, 0.0, 5.0,
              low_open=True)
    d = check('tyre_air_volume_m3', 'rim_diameter_m', rim_diameter_m, 0.0, 10.0,
              low_open=True)
    return 2.0 * math.pi * (0.5 * d + 0.5 * h) * (math.pi / 4.0) * b * h


#: The FEDA tyre's air volume: 0.142 m^3.
FEDA_AIR_VOLUME_M3 = tyre_air_volume_m3(0.335, 0.65 * 0.335, FEDA_RIM_DIAMETER_M)


def rate_kpa_per_s(flow_m3_per_s, volume_m3, atmospheric_kpa=P_ATM_KPA):
    """Pressure rate of a tyre of ``volume_m3`` fed ``flow_m3_per_s`` of free air."""
    return atmospheric_kpa * flow_m3_per_s / volume_m3


def flow_m3_per_s(rate, volume_m3, atmospheric_kpa=P_ATM_KPA):
    """Free-air flow that raises a tyre of ``volume_m3`` at ``rate`` kPa/s."""
    return rate * volume_m3 / atmospheric_kpa


@dataclass(frozen=True)
class CompressorConfig:
    """The air supply's parameters (defaults and sources: module docstring).

    ``flow_lpm``: free air delivery, L/min; ``reserve_volume_l``: the reserve tank;
    ``reserve_initial_kpa``: its gauge pressure at the start; ``reserve_threshold_kpa``:
    brake priority (no inflation below); ``reserve_max_kpa``: governor cut-out;
    ``deflation_rate_kpa_per_s``: the fastest vent of one tyre; ``brake_air_lps``: free
    air the brakes use per second while braking (the offline drive's consumer
    [assumption: 1 L/s]); ``atmospheric_kpa``.
    """

    flow_lpm: float = 260.0
    reserve_volume_l: float = 120.0
    reserve_initial_kpa: float = 862.0
    reserve_threshold_kpa: float = 586.0
    reserve_max_kpa: float = 862.0
    deflation_rate_kpa_per_s: float = 2.0
    brake_air_lps: float = 1.0
    atmospheric_kpa: float = P_ATM_KPA

    def __post_init__(self):
        name = 'CompressorConfig'
        check(name, 'flow_lpm', self.flow_lpm, 0.0, 1e5, low_open=True)
        check(name, 'reserve_volume_l', self.reserve_volume_l, 0.0, 1e5, low_open=True)
        check(name, 'reserve_max_kpa', self.reserve_max_kpa, 0.0, 1e4, low_open=True)
        check(name, 'reserve_threshold_kpa', self.reserve_threshold_kpa, 0.0,
              self.reserve_max_kpa)
        check(name, 'reserve_initial_kpa', self.reserve_initial_kpa, 0.0,
              self.reserve_max_kpa)
        check(name, 'deflation_rate_kpa_per_s', self.deflation_rate_kpa_per_s, 0.0, 1e4,
              low_open=True)
        check(name, 'brake_air_lps', self.brake_air_lps, 0.0, 1e4)
        check(name, 'atmospheric_kpa', self.atmospheric_kpa, 50.0, 120.0)

    @property
    def flow_m3_per_s(self):
        """Free air delivery, m^3/s."""
        return self.flow_lpm / 60_000.0

    @property
    def reserve_volume_m3(self):
        """Reserve volume, m^3."""
        return self.reserve_volume_l / 1000.0

    def inflation_rate_kpa_per_s(self, volume_m3, wheels=1):
        """Rate of each of ``wheels`` tyres of ``volume_m3`` inflating together on the
        whole flow (the planner's budget)."""
        if wheels < 1:
            raise ParameterError(f'CompressorConfig.inflation_rate_kpa_per_s: wheels = '
                                 f'{wheels!r}; expected >= 1')
        return rate_kpa_per_s(self.flow_m3_per_s / wheels, volume_m3, self.atmospheric_kpa)


@dataclass(frozen=True)
class CompressorStep:
    """What one :meth:`Compressor.step` did: the granted rate of every wheel (kPa/s,
    positive inflating, negative venting), the free-air flow each inflating wheel got
    (m^3/s), the reserve after the step (kPa), whether brake priority held the inflation,
    and the flow that charged the reserve (m^3/s)."""

    rates_kpa_per_s: dict
    flows_m3_per_s: dict
    reserve_kpa: float
    brake_priority: bool
    to_reserve_m3_per_s: float


def share(demands, available):
    """Equal shares of ``available`` among ``demands`` (name -> wanted amount >= 0) where
    a demand below its share keeps only what it wants and leaves the rest to the others
    (max-min fairness). Returns name -> granted."""
    granted = {}
    left = max(float(available), 0.0)
    pending = sorted(((float(v), k) for k, v in demands.items() if v > 0.0))
    for i, (want, name) in enumerate(pending):
        part = left / (len(pending) - i)
        got = min(want, part)
        granted[name] = got
        left -= got
    for name, value in demands.items():
        granted.setdefault(name, 0.0)
    return granted


class Compressor:
    """The shared air supply of a vehicle; see the module docstring.

    ``volumes``: wheel name -> tyre air volume (m^3). State: :attr:`reserve_kpa`.
    """

    def __init__(self, config: CompressorConfig, volumes):
        if not isinstance(config, CompressorConfig):
            raise ParameterError(f'Compressor: config must be a CompressorConfig, got '
                                 f'{type(config).__name__}')
        self.config = config
        self.volumes = {str(k): check('Compressor', f'volumes[{k!r}]', v, 0.0, 100.0,
                                      low_open=True) for k, v in dict(volumes).items()}
        if not self.volumes:
            raise ParameterError('Compressor: no wheels (volumes is empty)')
        self.reserve_kpa = config.reserve_initial_kpa

    @property
    def brake_priority(self):
        """True while the reserve is below the threshold: no inflation."""
        return self.reserve_kpa < self.config.reserve_threshold_kpa

    def allocate(self, demands):
        """Granted rates (kPa/s) for ``demands`` (wheel -> wanted rate, kPa/s; positive
        inflates) at the current reserve, without changing the state. Returns
        (rates, flows m^3/s of the inflating wheels)."""
        cfg = self.config
        unknown = sorted(set(demands) - set(self.volumes))
        if unknown:
            raise ParameterError(f'Compressor.allocate: unknown wheel {unknown[0]!r}; wheels '
                                 + ', '.join(self.volumes))
        rates, wanted = {}, {}
        for wheel, rate in demands.items():
            rate = check('Compressor', f'demand[{wheel!r}]', rate)
            if rate < 0.0:
                rates[wheel] = max(rate, -cfg.deflation_rate_kpa_per_s)
            elif rate > 0.0:
                wanted[wheel] = flow_m3_per_s(rate, self.volumes[wheel], cfg.atmospheric_kpa)
            else:
                rates[wheel] = 0.0
        available = 0.0 if self.brake_priority else cfg.flow_m3_per_s
        flows = share(wanted, available)
        for wheel, flow in flows.items():
            rates[wheel] = rate_kpa_per_s(flow, self.volumes[wheel], cfg.atmospheric_kpa)
        return rates, flows

    def step(self, dt, demands, air_use_m3_per_s=0.0):
        """Grant ``demands`` (wheel -> kPa/s) over ``dt`` seconds and advance the reserve;
        ``air_use_m3_per_s``: free air the brakes (and other consumers) take from the
        reserve. Returns a :class:`CompressorStep`."""
        cfg = self.config
        dt = check('Compressor.step', 'dt', dt, 0.0, 3600.0, low_open=True)
        use = check('Compressor.step', 'air_use_m3_per_s', air_use_m3_per_s, 0.0, 100.0)
        held = self.brake_priority
        rates, flows = self.allocate(demands)
        spare = cfg.flow_m3_per_s - sum(flows.values())
        into = spare if self.reserve_kpa < cfg.reserve_max_kpa else 0.0
        change = cfg.atmospheric_kpa * (into - use) / cfg.reserve_volume_m3 * dt
        self.reserve_kpa = min(max(self.reserve_kpa + change, 0.0), cfg.reserve_max_kpa)
        return CompressorStep(rates, flows, self.reserve_kpa, held, into)


def demand_kpa_per_s(pressure_kpa, setpoint_kpa, dt, ctis):
    """The rate the CTIS's first-order lag asks for over ``dt`` (kPa/s): the exact lag
    step (``core.plant.Ctis``, setpoint clamped to its range) divided by dt."""
    target = ctis.clamp(setpoint_kpa)
    lagged = target + (pressure_kpa - target) * math.exp(-dt / ctis.time_constant_s)
    return (lagged - pressure_kpa) / dt


def step_pressure(pressure_kpa, setpoint_kpa, dt, ctis, granted_kpa_per_s):
    """The tyre pressure after ``dt`` when the lag asks for :func:`demand_kpa_per_s` and
    the air supply grants ``granted_kpa_per_s`` (same sign; the smaller magnitude wins)."""
    want = demand_kpa_per_s(pressure_kpa, setpoint_kpa, dt, ctis)
    if want >= 0.0:
        rate = min(want, max(granted_kpa_per_s, 0.0))
    else:
        rate = max(want, min(granted_kpa_per_s, 0.0))
    return ctis.clamp(pressure_kpa + rate * dt)
