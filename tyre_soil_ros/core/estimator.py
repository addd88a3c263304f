"""Soil-stiffness estimator: an extended Kalman filter (filterpy) on the three-mass model.

State (8): s = [Zw, Zs, Zss, Zw', Zs', Zss', theta, mu] with theta = ln K_soil, the series
soil stiffness K_soil = 1/(1/Ks + 1/Kss), and mu = ln of a scale factor on the soil masses
(Ms, Mss -> e^mu Ms, e^mu Mss), both random walks. Inputs: the measured wheel load F and
the actuator force fa, measured or commanded (held over the step, as the plant does).
Measurements: the wheel [Zw, Zw'] and the tyre deflection [Zw - Zs, Zw' - Zs'] (velocity
parts optional).

What is identifiable (doc/estimator.md): at rest the measurements give Zs = Zw - (Zw - Zs) and
F, hence only F / Zs = K_soil. How K_soil splits into Ks and Kss shows only in the dynamics
(the sub-soil mode), weakly, and is confounded with the soil masses. So the filter estimates
K_soil and takes the split fraction f (1/Kss = f / K_soil), the soil damping Cs and the
soil masses' ratio Ms : Mss as known priors from the soil identification of a nominal profile
(core.soil.identify), and the tyre's Kt, Ct from the tyre model at the measured pressure
(core.params.Tyre). The masses' common scale (they vary by a factor 7 across the library, and
a wrong mass makes the transients after a load step or terrain change look like a wrong
stiffness) is identifiable from those transients and is estimated (mu); at rest it is not
observable and keeps its prior. Logarithms keep stiffness and masses positive and make their
uncertainties relative.

Why an EKF and not a UKF: the model is linear in the state for a frozen stiffness, so the
only nonlinearity is theta multiplying the states. The EKF propagates the state with the exact
zero-order-hold discretisation of the same (A, B) as core.model (cached for the frozen
stiffness and refreshed when theta has moved by more than ``refresh_tolerance``; in between
the transition is corrected to first order in theta with its exact derivative), which a UKF's
15 sigma points per step would have to repeat at 15 times the cost at 1 kHz.

Time is an argument: ``predict(dt, load, force)`` and ``update(sensor, z)`` never read a clock.
"""

from dataclasses import dataclass, field, replace
import math

from filterpy.kalman import ExtendedKalmanFilter
import numpy as np
from scipy.linalg import expm
from scipy.stats import chi2

from .errors import ParameterError
from .model import INPUT_FORCES
from .params import check, Soil, Tyre
from .soil import identify, IdentificationOptions

#: Names of the filter state components, in order.
STATE_NAMES = ('wheel_m', 'soil_m', 'subsoil_m', 'wheel_mps', 'soil_mps', 'subsoil_mps',
               'log_soil_stiffness', 'log_soil_mass_scale')
NX = len(STATE_NAMES)
#: Sensors the filter updates with and their measurement rows (position, velocity).
SENSORS = ('wheel', 'deflection')
_H = {
    'wheel': np.array([[1.0, 0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, 0, 0, 0, 0]]),
    'deflection': np.array([[1.0, -1.0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, -1.0, 0, 0, 0]]),
}
#: Prediction step lengths are rounded to this (s).
DT_QUANTUM_S = 1e-4
#: Plausible measurement ranges (m, m/s): a value outside is 'impossible', not an outlier.
POSITION_LIMIT_M = (-0.5, 2.0)
VELOCITY_LIMIT_MPS = 20.0


@dataclass(frozen=True)
class Noise:
    """Noise model (standard deviations; runtime-changeable).

    Measurement noise: per-sample standard deviations of the sensors. Process noise:
    ``accel_noise`` is the spectral density of a white acceleration disturbance on each mass
    (m/s^2/sqrt(Hz), for model mismatch), ``load_noise_n`` the noise of the measured load that
    drives the prediction (it enters as process noise through B), ``force_noise_n`` that of
    the actuator force input (the same way; 0 for a force known exactly), ``stiffness_walk`` the
    random-walk density of ln K_soil (1/sqrt(s)), ``mass_walk`` that of the log mass scale.
    """

    wheel_position_m: float = 0.5e-3
    wheel_velocity_mps: float = 0.01
    deflection_m: float = 0.5e-3
    deflection_rate_mps: float = 0.01
    load_noise_n: float = 50.0
    force_noise_n: float = 0.0
    accel_noise: float = 0.5
    subsoil_accel_noise: float = 0.05
    stiffness_walk: float = 0.003
    mass_walk: float = 0.003

    def __post_init__(self):
        for name in ('wheel_position_m', 'wheel_velocity_mps', 'deflection_m',
                     'deflection_rate_mps'):
            check('Noise', name, getattr(self, name), 0.0, 1.0, low_open=True)
        check('Noise', 'load_noise_n', self.load_noise_n, 0.0, 1e5)
        check('Noise', 'force_noise_n', self.force_noise_n, 0.0, 1e5)
        check('Noise', 'accel_noise', self.accel_noise, 0.0, 1e3)
        check('Noise', 'subsoil_accel_noise', self.subsoil_accel_noise, 0.0, 1e3)
        check('Noise', 'stiffness_walk', self.stiffness_walk, 0.0, 10.0)
        check('Noise', 'mass_walk', self.mass_walk, 0.0, 10.0)

    def r(self, sensor):
        """Measurement covariance (2x2) of a sensor."""
        if sensor == 'wheel':
            return np.diag([self.wheel_position_m ** 2, self.wheel_velocity_mps ** 2])
        return np.diag([self.deflection_m ** 2, self.deflection_rate_mps ** 2])


@dataclass(frozen=True)
class Gating:
    """Outlier gating and divergence detection (runtime-changeable).

    * ``gate_chi2``: an update whose squared Mahalanobis distance (NIS) exceeds this
      chi-square value (for 2 degrees of freedom; scaled to the quantile of the same
      probability for 1) is rejected as an outlier. Default 30: false rejection 3e-7.
    * ``max_consecutive_rejections``: that many rejections in a row is not an outlier but a
      model change (e.g. a terrain change): the filter re-initialises from the measurements.
    * ``nis_window`` / ``nis_alpha``: the mean NIS over a window must lie inside its
      two-sided (1 - alpha) chi-square bounds; ``divergence_windows`` windows in a row above
      the upper bound is divergence (re-initialise), below the lower bound is reported as
      over-conservative.
    """

    gate_chi2: float = 30.0
    max_consecutive_rejections: int = 3
    nis_window: int = 500
    nis_alpha: float = 0.001
    divergence_windows: int = 3
    adaptive_updates: int = 10
    adaptive_onset: float = 2.0
    adaptive_power: float = 2.0
    adaptive_max: float = 1e4
    model_change_q_scale: float = 100.0

    def __post_init__(self):
        check('Gating', 'gate_chi2', self.gate_chi2, 1.0, 1e6)
        check('Gating', 'max_consecutive_rejections', self.max_consecutive_rejections, 1, 1e6)
        check('Gating', 'nis_window', self.nis_window, 10, 1e6)
        check('Gating', 'nis_alpha', self.nis_alpha, 0.0, 0.5, low_open=True)
        check('Gating', 'divergence_windows', self.divergence_windows, 1, 1e4)

    def threshold(self, dim):
        """Gate threshold for a ``dim``-dimensional update (same false-rejection probability)."""
        if dim == 2:
            return self.gate_chi2
        return float(chi2.isf(chi2.sf(self.gate_chi2, 2), dim))

    def nis_bounds(self, dof):
        """Two-sided bounds of the mean of ``nis_window`` NIS values of ``dof`` each."""
        n = self.nis_window * dof
        return (float(chi2.ppf(self.nis_alpha / 2, n)) / self.nis_window,
                float(chi2.ppf(1 - self.nis_alpha / 2, n)) / self.nis_window)


@dataclass(frozen=True)
class EstimatorConfig:
    """Priors and structural settings of the filter.

    ``soil`` is the nominal profile whose identification (at the measured tyre pressure and
    ``nominal_load_n``) supplies Ms, Mss, Cs and the initial stiffness; ``options`` its split
    fraction and damping. ``initial_stiffness_n_per_m`` (0: the nominal profile's) and the
    initial standard deviations set the prior; ``stiffness_range`` bounds a plausible K_soil
    (outside: divergence).
    """

    soil: Soil
    tyre: Tyre = field(default_factory=Tyre)
    nominal_load_n: float = 16_929.0
    pressure_kpa: float = 276.0
    options: IdentificationOptions = IdentificationOptions()
    noise: Noise = Noise()
    gating: Gating = Gating()
    initial_stiffness_n_per_m: float = 0.0
    initial_position_sigma_m: float = 0.05
    initial_velocity_sigma_mps: float = 0.1
    initial_log_stiffness_sigma: float = 1.0
    initial_log_mass_sigma: float = 0.7
    stiffness_min_n_per_m: float = 1e3
    stiffness_max_n_per_m: float = 1e10
    refresh_tolerance: float = 1e-2
    mass_scale_limit: float = 5.0
    mass_learning_sigma: float = 0.01

    def __post_init__(self):
        check('EstimatorConfig', 'nominal_load_n', self.nominal_load_n, 0.0, 1e7, low_open=True)
        check('EstimatorConfig', 'pressure_kpa', self.pressure_kpa,
              self.tyre.pressure_min_kpa, self.tyre.pressure_max_kpa)
        check('EstimatorConfig', 'initial_stiffness_n_per_m', self.initial_stiffness_n_per_m,
              0.0, 1e10)
        check('EstimatorConfig', 'initial_position_sigma_m', self.initial_position_sigma_m,
              0.0, 10.0, low_open=True)
        check('EstimatorConfig', 'initial_velocity_sigma_mps', self.initial_velocity_sigma_mps,
              0.0, 100.0, low_open=True)
        check('EstimatorConfig', 'initial_log_stiffness_sigma',
              self.initial_log_stiffness_sigma, 0.0, 10.0, low_open=True)
        check('EstimatorConfig', 'initial_log_mass_sigma', self.initial_log_mass_sigma, 0.0,
              10.0, low_open=True)
        check('EstimatorConfig', 'stiffness_min_n_per_m', self.stiffness_min_n_per_m, 0.0,
              1e12, low_open=True)
        check('EstimatorConfig', 'stiffness_max_n_per_m', self.stiffness_max_n_per_m, 0.0,
              1e14, low_open=True)
        check('EstimatorConfig', 'refresh_tolerance', self.refresh_tolerance, 0.0, 0.1,
              low_open=True)
        check('EstimatorConfig', 'mass_scale_limit', self.mass_scale_limit, 1.0, 100.0)
        check('EstimatorConfig', 'mass_learning_sigma', self.mass_learning_sigma, 0.0, 10.0)
        if self.stiffness_min_n_per_m >= self.stiffness_max_n_per_m:
            raise ParameterError(
                f'EstimatorConfig.stiffness_min_n_per_m = {self.stiffness_min_n_per_m:g} must '
                f'be below stiffness_max_n_per_m = {self.stiffness_max_n_per_m:g}')

    def with_(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one measurement update."""

    accepted: bool
    reason: str                 # 'ok', 'non_finite', 'impossible', 'gated', 'reinitialised'
    nis: float                  # squared Mahalanobis distance of the innovation (nan if none)
    dof: int
    innovation: np.ndarray      # z - H x (nan if none)


@dataclass(frozen=True)
class Estimate:
    """The filter's published quantities with their standard deviations."""

    sinkage_m: float
    sinkage_sigma_m: float
    deflection_m: float
    deflection_sigma_m: float
    stiffness_n_per_m: float
    stiffness_sigma_n_per_m: float
    state: np.ndarray           # [Zw, Zs, Zss, Zw', Zs', Zss']
    state_sigma: np.ndarray
    valid: bool


class SoilStiffnessEKF:
    """Extended Kalman filter for the sinkage and the series soil stiffness.

    Wraps :class:`filterpy.kalman.ExtendedKalmanFilter`: this class builds the transition,
    its Jacobian and Q (one place, :meth:`_transition` and :meth:`_process_noise`), gates
    and validates measurements and watches the filter's health; filterpy does the covariance
    propagation and the Joseph-form update.
    """

    def __init__(self, config: EstimatorConfig):
        self._ekf = ExtendedKalmanFilter(dim_x=NX, dim_z=2, dim_u=2)
        # filterpy's documented extension point for a nonlinear state propagation.
        self._ekf.predict_x = self._propagate
        self.counters = {}
        self.reinit_reasons = {}
        self._last_z = {}
        self._last_load = None
        self._steps = 0
        self._gated_step = {}
        self.last_nis_window_mean = math.nan
        self._config = config
        self._pressure_kpa = config.pressure_kpa
        self._set_priors()
        self.reset()

    # -- configuration -------------------------------------------------------------------
    @property
    def config(self):
        """The current :class:`EstimatorConfig`."""
        return self._config

    def set_noise(self, noise: Noise):
        """Change the noise model (takes effect at the next step)."""
        self._config = self._config.with_(noise=noise)

    def set_gating(self, gating: Gating):
        """Change gating and divergence settings (clears the NIS window)."""
        self._config = self._config.with_(gating=gating)
        self._nis_window_values = []

    def set_config(self, config: EstimatorConfig):
        """Replace the configuration; priors take effect now, the initial state at reset()."""
        self._config = config
        self._set_priors()

    def set_tyre_pressure(self, pressure_kpa):
        """Take Kt, Ct (and the patch-dependent Ms, Mss, Cs) at a measured tyre pressure."""
        tyre = self._config.tyre
        p = min(max(float(pressure_kpa), tyre.pressure_min_kpa), tyre.pressure_max_kpa)
        if abs(p - self._pressure_kpa) > 1e-9:
            self._pressure_kpa = p
            self._set_priors()

    def _set_priors(self):
        cfg = self._config
        ident = identify(cfg.soil, cfg.tyre, self._pressure_kpa, cfg.nominal_load_n,
                         cfg.options)
        e = ident.elements
        self._elements = e
        self._nominal_stiffness = ident.soil_stiffness_n_per_m
        f = cfg.options.subsoil_compliance_fraction
        # Ks = K/(1 - f), Kss = K/f: both proportional to K = exp(theta).
        self._ks_per_k, self._kss_per_k = 1.0 / (1.0 - f), 1.0 / f
        c = np.array([[e.ct, -e.ct, 0.0], [-e.ct, e.ct + e.cs, -e.cs],
                      [0.0, -e.cs, e.cs + e.css]])
        kt = np.array([[e.kt, -e.kt, 0.0], [-e.kt, e.kt, 0.0], [0.0, 0.0, 0.0]])
        ks = np.array([[0.0, 0.0, 0.0], [0.0, self._ks_per_k, -self._ks_per_k],
                       [0.0, -self._ks_per_k, self._ks_per_k + self._kss_per_k]])
        # core.model.state_matrices with Ks, Kss = K/(1-f), K/f and Ms, Mss scaled by e^mu:
        # A(theta, mu) = Aw + e^-mu (As0 + e^theta As1), B = Bw + e^-mu Bs, where the
        # w parts hold the kinematic rows and the wheel's equation, the s parts the soil's.
        minv = np.array([1.0 / e.mw, 1.0 / e.ms, 1.0 / e.mss])
        self._aw = np.zeros((6, 6))
        self._aw[:3, 3:] = np.eye(3)
        self._as0 = np.zeros((6, 6))
        self._as1 = np.zeros((6, 6))
        lower0 = np.hstack([-minv[:, None] * kt, -minv[:, None] * c])
        lower1 = np.hstack([-minv[:, None] * ks, np.zeros((3, 3))])
        self._aw[3, :] = lower0[0]
        self._as0[4:, :] = lower0[1:]
        self._as1[4:, :] = lower1[1:]
        b = minv[:, None] * INPUT_FORCES
        self._bw = np.zeros((6, 2))
        self._bw[3] = b[0]
        self._bs = np.zeros((6, 2))
        self._bs[4:] = b[1:]
        self._cache = None

    # -- state ---------------------------------------------------------------------------
    def reset(self, wheel=None, deflection=None, load_n=None, reason=None):
        """(Re-)initialise: positions from measurements if given, else the nominal statics.

        ``wheel`` / ``deflection`` are [position, (velocity)]; with both, Zs = Zw - delta, Zss
        takes the prior split (Zss = f Zs) and K_soil = F / Zs if the sinkage is at least
        1 mm, else the prior stiffness. ``reason`` (if given) is counted as a
        re-initialisation.
        """
        cfg = self._config
        k0 = cfg.initial_stiffness_n_per_m or self._nominal_stiffness
        f = cfg.options.subsoil_compliance_fraction
        load = cfg.nominal_load_n if load_n is None else float(load_n)
        x = np.zeros(NX)
        if wheel is not None and deflection is not None:
            zw, zd = float(wheel[0]), float(deflection[0])
            zs = zw - zd
            vw = float(wheel[1]) if len(wheel) > 1 else 0.0
            vd = float(deflection[1]) if len(deflection) > 1 else 0.0
            if zs > 1e-3 and load > 0.0:
                k0 = min(max(load / zs, cfg.stiffness_min_n_per_m), cfg.stiffness_max_n_per_m)
            x[:6] = [zw, zs, f * zs, vw, vw - vd, f * (vw - vd)]
            pos_sigma = np.array([cfg.noise.wheel_position_m,
                                  math.hypot(cfg.noise.wheel_position_m, cfg.noise.deflection_m),
                                  max(f * zs, cfg.initial_position_sigma_m)])
        else:
            zss = load * f / k0
            zs = load / k0
            x[:6] = [zs + load / self._elements.kt, zs, zss, 0.0, 0.0, 0.0]
            pos_sigma = np.full(3, cfg.initial_position_sigma_m)
        x[6] = math.log(k0)
        x[7] = 0.0
        sig = np.concatenate([pos_sigma, np.full(3, cfg.initial_velocity_sigma_mps),
                              [cfg.initial_log_stiffness_sigma, cfg.initial_log_mass_sigma]])
        self._ekf.x = x
        self._ekf.P = np.diag(sig ** 2)
        self._cache = None
        self._rejections_in_row = dict.fromkeys(SENSORS, 0)
        self._nis_window_values = []
        self._nis_windows_high = 0
        self.nis_state = 'ok'
        self.nis_ema = 1.0
        self.q_scale = 1.0
        self.last_update = None
        self.valid = True
        if reason is not None:
            self.reinit_reasons[reason] = self.reinit_reasons.get(reason, 0) + 1

    @property
    def x(self):
        """Filter state [Zw, Zs, Zss, Zw', Zs', Zss', ln K, ln mass scale] (copy)."""
        return self._ekf.x.copy()

    @property
    def P(self):
        """State covariance (copy)."""
        return self._ekf.P.copy()

    @property
    def elements(self):
        """The model elements in use, with the current stiffness and mass estimates."""
        k, m = math.exp(self._ekf.x[6]), math.exp(self._ekf.x[7])
        e = self._elements
        return e.replace(ks=k * self._ks_per_k, kss=k * self._kss_per_k, ms=m * e.ms,
                         mss=m * e.mss)

    def estimate(self):
        """Sinkage, deflection, stiffness and the state with standard deviations."""
        x, p = self._ekf.x, self._ekf.P
        var_zs = p[1, 1]
        var_d = p[0, 0] + p[1, 1] - 2.0 * p[0, 1]
        k = math.exp(x[6])
        # ln K ~ N(theta, s^2): report the median exp(theta) and the delta-method sigma.
        return Estimate(sinkage_m=float(x[1]), sinkage_sigma_m=math.sqrt(max(var_zs, 0.0)),
                        deflection_m=float(x[0] - x[1]),
                        deflection_sigma_m=math.sqrt(max(var_d, 0.0)),
                        stiffness_n_per_m=k,
                        stiffness_sigma_n_per_m=k * math.sqrt(max(p[6, 6], 0.0)),
                        state=x[:6].copy(),
                        state_sigma=np.sqrt(np.maximum(np.diag(p)[:6], 0.0)),
                        valid=bool(self.valid))

    # -- prediction ----------------------------------------------------------------------
    def _zoh(self, dt, theta, mu):
        """Exact ZOH of (A(theta, mu), B(mu)): expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
        k, em = math.exp(theta), math.exp(-mu)
        m = np.zeros((8, 8))
        m[:6, :6] = (self._aw + em * (self._as0 + k * self._as1)) * dt
        m[:6, 6:] = (self._bw + em * self._bs) * dt
        return expm(m)[:6]

    def _transition(self, dt, theta, mu):
        """(Ad, Bd, dAd/dtheta, dBd/dtheta, dAd/dmu, dBd/dmu) at (theta, mu), cached.

        The exact ZOH matrices (the discretisation of core.model) are computed at a frozen
        (theta_c, mu_c) with their derivatives (forward differences of the exact ZOH with a
        step of 1e-5, three 8x8 matrix exponentials: measured nine times cheaper than the
        exact Frechet derivative from one 24x24 block exponential, and accurate to 1e-5
        relative) and refreshed when theta or mu has moved by more than
        ``refresh_tolerance``; in between they are corrected to first order, so the
        transition is continuous in the parameters. One entry is kept per step length (a
        few: stamps on a jittery clock give many distinct dt, see :meth:`predict`).
        """
        if self._cache is None:
            self._cache = {}
        c = self._cache.get(dt)
        tol = self._config.refresh_tolerance
        if c is None or abs(theta - c[1]) > tol or abs(mu - c[2]) > tol:
            if c is None and len(self._cache) >= 16:
                self._cache.clear()
            h = 1e-5
            phi = self._zoh(dt, theta, mu)
            d_theta = (self._zoh(dt, theta + h, mu) - phi) / h
            d_mu = (self._zoh(dt, theta, mu + h) - phi) / h
            c = self._cache[dt] = (dt, theta, mu, phi[:, :6], phi[:, 6:], d_theta[:, :6],
                                   d_theta[:, 6:], d_mu[:, :6], d_mu[:, 6:])
            self.counters['discretisations'] = self.counters.get('discretisations', 0) + 1
        _, theta_c, mu_c, ad, bd, dad_t, dbd_t, dad_m, dbd_m = c
        d_t, d_m = theta - theta_c, mu - mu_c
        return (ad + d_t * dad_t + d_m * dad_m, bd + d_t * dbd_t + d_m * dbd_m,
                dad_t, dbd_t, dad_m, dbd_m)

    def _process_noise(self, dt, bd):
        """Q: load and force noise through Bd, white acceleration on each mass, random walk
        on ln K."""
        n = self._config.noise
        q = np.zeros((NX, NX))
        b_load, b_force = bd[:, 0], bd[:, 1]
        q[:6, :6] = (np.outer(b_load, b_load) * n.load_noise_n ** 2
                     + np.outer(b_force, b_force) * n.force_noise_n ** 2)
        # Covariance matching (Mehra 1972): while the innovations are larger than the filter
        # predicts, the acceleration noise is scaled up so the measured states follow the
        # measurements instead of a model that is (for now) wrong.
        # The sub-soil mass is not measured: noise on it would let Zss absorb a wrong
        # stiffness (Zs = F/Ks + Zss), so it gets its own, unscaled density.
        for i, qa in enumerate((n.accel_noise ** 2 * self.q_scale,
                                n.accel_noise ** 2 * self.q_scale,
                                n.subsoil_accel_noise ** 2)):
            # Discrete white-noise acceleration: [[dt^3/3, dt^2/2], [dt^2/2, dt]] qa.
            q[i, i] += qa * dt ** 3 / 3.0
            q[i, i + 3] += qa * dt ** 2 / 2.0
            q[i + 3, i] += qa * dt ** 2 / 2.0
            q[i + 3, i + 3] += qa * dt
        q[6, 6] = n.stiffness_walk ** 2 * dt
        q[7, 7] = n.mass_walk ** 2 * dt
        return q

    def _propagate(self, u):
        # filterpy calls this from predict(); self._next holds f(x, u) computed with F.
        self._ekf.x = self._next

    def predict(self, dt, load_n, force_n=0.0):
        """Advance the filter by dt (s) with the load F and actuator force fa held (N)."""
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ParameterError(f'SoilStiffnessEKF.predict: dt = {dt}; expected dt > 0')
        # Step lengths are quantised to DT_QUANTUM_S (at least one quantum) so that a jittery
        # stamp sequence reuses a few cached exact discretisations instead of computing one
        # per step; the timing error (<= half a quantum, 50 us) moves the state by less than
        # 0.05 mm at 1 m/s, a tenth of the position noise.
        dt = max(round(dt / DT_QUANTUM_S), 1) * DT_QUANTUM_S
        u = np.array([float(load_n), float(force_n)])
        if not np.all(np.isfinite(u)):
            raise ParameterError(f'SoilStiffnessEKF.predict: inputs {u} are not finite')
        self._last_load = u[0]
        x = self._ekf.x
        ad, bd, dad_t, dbd_t, dad_m, dbd_m = self._transition(dt, x[6], x[7])
        jac = np.eye(NX)
        jac[:6, :6] = ad
        jac[:6, 6] = dad_t @ x[:6] + dbd_t @ u
        jac[:6, 7] = dad_m @ x[:6] + dbd_m @ u
        nxt = x.copy()
        nxt[:6] = ad @ x[:6] + bd @ u
        self._next = nxt
        self._ekf.F = jac
        self._ekf.Q = self._process_noise(dt, bd)
        self._ekf.predict(u)
        self._steps += 1
        self._check_health()

    # -- update --------------------------------------------------------------------------
    def _count(self, key):
        self.counters[key] = self.counters.get(key, 0) + 1

    def update(self, sensor, z):
        """Update with a measurement [position] or [position, velocity] of ``sensor``.

        Non-finite or impossible values and outliers (NIS above the gate) are rejected
        without touching the state; a run of ``max_consecutive_rejections`` gated updates
        re-initialises the filter from the measurement.
        """
        if sensor not in _H:
            raise ParameterError(f'SoilStiffnessEKF.update: sensor = {sensor!r}; '
                                 f'expected one of {SENSORS}')
        z = np.asarray(z, dtype=float).ravel()
        dim = z.size
        nan2 = np.full(dim if dim in (1, 2) else 2, np.nan)
        if dim not in (1, 2):
            self._count('wrong_length')
            return self._result(False, 'wrong_length', nan2, dim)
        if not np.all(np.isfinite(z)):
            self._count('non_finite')
            return self._result(False, 'non_finite', nan2, dim)
        if not (POSITION_LIMIT_M[0] <= z[0] <= POSITION_LIMIT_M[1]) or (
                dim == 2 and abs(z[1]) > VELOCITY_LIMIT_MPS):
            self._count('impossible')
            return self._result(False, 'impossible', nan2, dim)
        h = _H[sensor][:dim]
        r = self._config.noise.r(sensor)[:dim, :dim]
        x, p = self._ekf.x, self._ekf.P
        y = z - h @ x
        s = h @ p @ h.T + r
        try:
            nis = float(y @ np.linalg.solve(s, y))
        except np.linalg.LinAlgError:
            nis = math.inf
        gating = self._config.gating
        forced = False
        if not nis <= gating.threshold(dim):
            self._count('gated')
            self._rejections_in_row[sensor] += 1
            # A second gated update while the recent innovations were already far too large
            # (covariance matching at its strongest) is a model change, not another outlier.
            alarmed = self._rejections_in_row[sensor] >= 2 and \
                self.q_scale >= gating.model_change_q_scale
            self._record_nis(nis, dim)
            # Both sensors gated at the same time is not an outlier of one sensor (their
            # noises are independent) but the model failing: treat it as a model change.
            both = any(self._gated_step.get(other) == self._steps
                       for other in SENSORS if other != sensor)
            self._gated_step[sensor] = self._steps
            if not (both or alarmed) and \
                    self._rejections_in_row[sensor] < gating.max_consecutive_rejections:
                return self._result(False, 'gated', y, dim, nis)
            # Not an outlier but a model change (a terrain change): open the covariance
            # and take this measurement.
            self._count('model_change')
            self.reinit_reasons['persistent_rejection'] = \
                self.reinit_reasons.get('persistent_rejection', 0) + 1
            self.inflate()
            forced = True
        self._rejections_in_row[sensor] = 0
        p = self._ekf.P
        if p[6, 6] > self._config.mass_learning_sigma ** 2:
            # While K is still uncertain, mu is a "consider" parameter (Schmidt): its
            # uncertainty widens the prediction through the Jacobian but the update does not
            # move it (zero cross-covariance, hence zero gain). Otherwise a stiffness error
            # early in a transient is explained as a mass error (a slower response) and mu
            # runs away.
            p[7, :7] = 0.0
            p[:7, 7] = 0.0
            self._count('mass_considered')
        self._ekf.update(z, lambda _x: h, lambda s_: h @ s_, R=r)
        self._last_z[sensor] = z
        if not forced:
            self._record_nis(nis, dim)
        # Joseph form keeps P positive semi-definite; symmetrise the rounding here and leave
        # the full health check (finite, Cholesky, range) to the next predict.
        ekf = self._ekf
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        self._count('updates')
        if forced:
            return self._result(True, 'model_change', y, dim, nis)
        return self._result(True, 'ok', y, dim, nis)

    def inflate(self):
        """Keep the state, reset the covariance to the initial one (no correlations).

        Used when the innovations say the model changed (a run of gated updates): the
        mechanical states re-converge on the next measurements and ln K on the dynamics.
        """
        cfg = self._config
        sig = np.concatenate([np.full(3, cfg.initial_position_sigma_m),
                              np.full(3, cfg.initial_velocity_sigma_mps),
                              [cfg.initial_log_stiffness_sigma, cfg.initial_log_mass_sigma]])
        self._ekf.P = np.diag(sig ** 2)
        self._nis_window_values = []
        self._nis_windows_high = 0

    def _reinit_from_measurement(self, sensor, z, reason):
        self._last_z[sensor] = z
        self._reinit_from_measurement_latest(reason)

    def _result(self, accepted, reason, y, dim, nis=math.nan):
        res = UpdateResult(accepted=accepted, reason=reason, nis=float(nis), dof=dim,
                           innovation=np.asarray(y, dtype=float))
        self.last_update = res
        return res

    def _record_nis(self, nis, dim):
        g = self._config.gating
        a = 1.0 / g.adaptive_updates
        self.nis_ema += a * (min(nis / dim, 1e4) - self.nis_ema)
        r = self.nis_ema
        self.q_scale = 1.0 if r <= g.adaptive_onset else min(
            (r / g.adaptive_onset) ** g.adaptive_power, g.adaptive_max)
        values = self._nis_window_values
        # Normalise to 2 dof so 1-D and 2-D updates share one window (mean dof 2).
        values.append(min(nis, 1e6) * 2.0 / dim)
        if len(values) < g.nis_window:
            return
        mean = sum(values) / len(values)
        values.clear()
        low, high = g.nis_bounds(2)
        if mean > high:
            self._nis_windows_high += 1
            self.nis_state = 'high'
            if self._nis_windows_high >= g.divergence_windows:
                self._count('divergence_nis')
                self._reinit_from_measurement_latest('nis_divergence')
        else:
            self._nis_windows_high = 0
            self.nis_state = 'low' if mean < low else 'ok'
        self.last_nis_window_mean = mean

    def _reinit_from_measurement_latest(self, reason):
        """Re-initialise on the latest accepted measurements and the latest load."""
        last = self._last_z
        self.reset(last.get('wheel'), last.get('deflection'), self._last_load, reason=reason)

    # -- health --------------------------------------------------------------------------
    def _check_health(self):
        """Symmetrise P, check it is positive definite, the state finite and K plausible."""
        ekf = self._ekf
        p = 0.5 * (ekf.P + ekf.P.T)
        ekf.P = p
        reason = None
        if not (np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(p))):
            reason = 'non_finite_state'
        elif np.any(np.abs(ekf.x[:3]) > 2.0 * POSITION_LIMIT_M[1]) or np.any(
                np.abs(ekf.x[3:6]) > 2.0 * VELOCITY_LIMIT_MPS):
            # Finite but physically absurd (metres of sinkage): a diverged filter.
            reason = 'state_out_of_range'
        else:
            try:
                np.linalg.cholesky(p)
            except np.linalg.LinAlgError:
                reason = 'covariance_not_pd'
        if reason is None:
            # ln K cannot make K negative; a K outside the plausible range is clamped
            # (counted) - an unidentifiably stiff soil (sinkage below the sensor noise)
            # drives it up without bound.
            cfg = self._config
            lo, hi = math.log(cfg.stiffness_min_n_per_m), math.log(cfg.stiffness_max_n_per_m)
            if not lo <= ekf.x[6] <= hi:
                ekf.x[6] = min(max(ekf.x[6], lo), hi)
                self._count('stiffness_clamped')
            mu_max = math.log(cfg.mass_scale_limit)
            if abs(ekf.x[7]) > mu_max:
                ekf.x[7] = min(max(ekf.x[7], -mu_max), mu_max)
                self._count('mass_scale_clamped')
        if reason is not None:
            self._count(reason)
            self._reinit_from_measurement_latest(reason)


def chi2_bounds(dof, probability=0.95):
    """Two-sided chi-square interval holding ``probability`` of a consistent NEES/NIS."""
    a = (1.0 - probability) / 2.0
    return float(chi2.ppf(a, dof)), float(chi2.ppf(1.0 - a, dof))


def nees(estimator, truth_state, truth_stiffness, components=(1, 'deflection', 6)):
    """Normalised estimation error squared of selected quantities.

    ``components`` are state indices or ``'deflection'`` (Zw - Zs); index 6 is ln K.
    Returns (nees, dof).
    """
    x, p = estimator.x, estimator.P
    truth = np.concatenate([np.asarray(truth_state, dtype=float)[:6],
                            [math.log(truth_stiffness), 0.0]])
    rows = []
    for c in components:
        row = np.zeros(NX)
        if c == 'deflection':
            row[0], row[1] = 1.0, -1.0
        else:
            row[c] = 1.0
        rows.append(row)
    t = np.array(rows)
    e = t @ (x - truth)
    s = t @ p @ t.T
    return float(e @ np.linalg.solve(s, e)), len(rows)
