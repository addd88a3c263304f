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

The pieces, one idea a module: the settings (:mod:`.estimator_config`: :class:`Noise`,
:class:`Gating`, :class:`EstimatorConfig`), the augmented model with its discretisation and
process noise (:mod:`.estimator_model`), gating, NIS consistency and the state checks
(:mod:`.estimator_health`); this module is the filter that owns filterpy's
``ExtendedKalmanFilter`` and re-initialises it.
"""

from dataclasses import dataclass
import math
import operator

from filterpy.kalman import ExtendedKalmanFilter
import numpy as np

from .errors import ParameterError
from .estimator_config import EstimatorConfig, Gating, IDENTIFIABLE_SINKAGE_M, Noise
from .estimator_health import (chi2_bounds, clamp_parameters, Consistency, nees,
                               state_problem)
from .estimator_model import (AugmentedModel, DT_QUANTUM_S, H, NX, POSITION_LIMIT_M,
                              process_noise, SENSORS, STATE_NAMES, VELOCITY_LIMIT_MPS)

__all__ = ['chi2_bounds', 'DT_QUANTUM_S', 'Estimate', 'EstimatorConfig', 'Gating', 'nees',
           'Noise', 'NX', 'SENSORS', 'SoilStiffnessEKF', 'STATE_NAMES', 'UpdateResult']


#: Variance of ln K above which the prediction carries its second-order term (sigma 0.03).
SECOND_ORDER_VARIANCE = 1e-3
#: The measurement rows of each sensor by measurement length (1: position, 2: with velocity).
_H_ROWS = {(sensor, dim): np.ascontiguousarray(h[:dim]) for sensor, h in H.items()
           for dim in (1, 2)}
#: filterpy's measurement callbacks of each sensor and length: (HJacobian, Hx), made once.
_H_FUNCS = {key: ((lambda _x, h=h: h), (lambda s_, h=h: h @ s_)) for key, h in _H_ROWS.items()}
#: Where a sensor's rows read the state: (index, index subtracted or None) of its position
#: and of its velocity (H is a selection, or a difference of two states: core.estimator_model).
_H_INDEX = {sensor: tuple((int(np.flatnonzero(row == 1.0)[0]),
                           int(np.flatnonzero(row == -1.0)[0]) if (row == -1.0).any() else None)
                          for row in h) for sensor, h in H.items()}
_EYE = np.eye(NX)
#: H^T of each sensor and length (the columns P H^T reads).
_H_ROWS_T = {key: np.ascontiguousarray(h.T) for key, h in _H_ROWS.items()}
#: The counter of each way an update treats the parameters (SoilStiffnessEKF._parameters).
_PARAMETER_COUNTERS = {'held': 'parameters_held', 'considered': 'mass_considered'}


def _innovation(sensor, values, xs):
    """z - H x of a sensor's measurement ``values`` (floats) at the state x (``xs``, a list
    of floats), and the indices its rows read (H x in plain floats: a row of H selects a
    state or the difference of two, so these are the same numbers as the matrix product,
    which adds only exact zeros)."""
    rows = _H_INDEX[sensor][:len(values)]
    return [v - (xs[i] if j is None else xs[i] - xs[j]) for v, (i, j) in zip(values, rows)], \
        rows


def _innovation_covariance(rows, p, r):
    """H P H^T + R of the rows (index pairs of :func:`_innovation`) as a flat list [a, b, d]
    (1-D: [a]); each entry the matrix product's number (it subtracts a row of P, then a
    column, as (H P) H^T does)."""
    def hph(ri, rj):
        i, k = ri
        j, m = rj
        if k is None:
            return p[i, j] if m is None else p[i, j] - p[i, m]
        if m is None:
            return p[i, j] - p[k, j]
        return (p[i, j] - p[k, j]) - (p[i, m] - p[k, m])
    if len(rows) == 1:
        return [float(hph(rows[0], rows[0]) + r[0, 0])]
    return [float(hph(rows[0], rows[0]) + r[0, 0]), float(hph(rows[0], rows[1]) + r[0, 1]),
            float(hph(rows[1], rows[1]) + r[1, 1])]


def _select(m, rows):
    """H M of a matrix M given as a list of rows, for H's rows as index pairs
    (:func:`_innovation`): each a row of M or the difference of two."""
    return [m[i] if j is None else [a - b for a, b in zip(m[i], m[j])] for i, j in rows]


def _dot(u, v):
    """The dot product of two short lists of floats."""
    return sum(map(operator.mul, u, v))


def _nis(y, s):
    """y^T S^-1 y of a 1- or 2-dimensional innovation y (floats) with S as
    :func:`_innovation_covariance` gives it ([a] or [a, b, d]; closed form; inf if S is not
    positive definite)."""
    if len(y) == 1:
        v = s[0]
        return y[0] ** 2 / v if v > 0.0 else math.inf
    a, b, d = s
    # S is symmetric: y0^2 / a + (y1 - b y0 / a)^2 / (d - b^2 / a), its Cholesky form (the
    # Schur complement keeps the precision an ill-conditioned S loses in a d - b^2).
    if not a > 0.0:
        return math.inf
    schur = d - b * b / a
    if not schur > 0.0:
        return math.inf
    y0, y1 = y
    return y0 * y0 / a + (y1 - b * y0 / a) ** 2 / schur


def _add_motion_noise(q, acc, rel, dt, tau):
    """Process noise of the soil's unmodelled dynamics over one step: the acceleration the
    model gives the soil and sub-soil masses (acc = (Zs'', Zss''), m/s^2, at the step's
    start, the same in a re-run whatever the cached discretisation) is uncertain by ``rel``
    of itself (their mass ratio and sub-soil damping are priors, not estimated:
    doc/estimator.md "Honest uncertainties"). That error is a force proportional to the
    motion, correlated over the transient, not white: it is taken as a white acceleration of
    density (rel acc)^2 2 tau (the white-noise equivalent of an error correlated over tau),
    so the velocity variance it adds over a transient does not shrink with the sample rate.
    Nil at rest. Returns q plus that noise (a new array; only its eight entries are added
    to)."""
    q = q.copy()
    for i, a in ((1, acc[0]), (2, acc[1])):
        qa = (rel * a) ** 2 * 2.0 * tau
        # Discrete white-noise acceleration: [[dt^3/3, dt^2/2], [dt^2/2, dt]] qa.
        c = qa * dt * dt / 2.0
        q[i, i] += qa * dt ** 3 / 3.0
        q[i, i + 3] += c
        q[i + 3, i] += c
        q[i + 3, i + 3] += qa * dt
    return q


def _symmetric(p):
    """0.5 (P + P^T), in one new array (the same numbers)."""
    s = p + p.T
    s *= 0.5
    return s


def _motion_noise(acc, rel, dt, tau):
    """The noise of :func:`_add_motion_noise` alone (an 8 x 8 matrix)."""
    return _add_motion_noise(np.zeros((NX, NX)), acc, rel, dt, tau)


@dataclass(frozen=True, slots=True)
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

    Wraps :class:`filterpy.kalman.ExtendedKalmanFilter`: the transition, its Jacobian and Q
    come from the :class:`~.estimator_model.AugmentedModel` (:attr:`model`), the gating
    verdicts and the NIS health from :class:`~.estimator_health.Consistency`; this class
    validates measurements, acts on those verdicts (inflate, re-initialise) and keeps the
    counters. filterpy does the covariance propagation and the Joseph-form update.
    """

    def __init__(self, config: EstimatorConfig):
        self._ekf = ExtendedKalmanFilter(dim_x=NX, dim_z=2, dim_u=2)
        # filterpy's documented extension point for a nonlinear state propagation.
        self._ekf.predict_x = self._propagate
        self.counters = {}
        self.reinit_reasons = {}
        self._last_z = {}
        self._last_load = None
        #: While True the updates leave ln K and the mass scale as they are (see update).
        self.hold_parameters = False
        #: Take the two sensors' measurements of one stamp in one filterpy update (the same
        #: numbers as two in turn: :meth:`update`); False: always one update a measurement.
        self.joint_updates = True
        #: The update held back for the other sensor's (_defer), or None: (sensor, z, dim, R,
        #: how it treats the parameters, P H^T, the gain K, the state after it), the last
        #: three as lists of floats.
        self._pending = None
        self._steps = 0
        self._unloaded = False
        #: The filter's time (s, the sum of its steps) and the last pressure input (kPa, s).
        self._time_s = 0.0
        self._pressure_input = None
        self._health = Consistency()
        self._gates = (None, {})        # (gating, {dim: gate threshold})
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
        self._settle()
        self._config = self._config.with_(noise=noise)
        self._noise_changed()

    def set_gating(self, gating: Gating):
        """Change gating and divergence settings (clears the NIS window)."""
        self._settle()
        self._config = self._config.with_(gating=gating)
        self._health.clear_window()

    def set_config(self, config: EstimatorConfig):
        """Replace the configuration; priors take effect now, the initial state at reset()."""
        self._settle()
        self._config = config
        self._set_priors()

    def set_tyre_pressure(self, pressure_kpa):
        """Take Kt, Ct (and the patch-dependent Ms, Mss, Cs) at a measured tyre pressure.

        ``pressure_kpa`` is the measured pressure low-passed with the time constant
        ``config.pressure_input_lag_s`` (the estimator node's ``pressure_time_constant_s``):
        the filter takes the pressure that low-pass lags, y + tau dy/dt (the inverse of a
        first-order lag, dy/dt from this call and the previous one over the filter's own
        time). Uncompensated, a CTIS ramp of 10 kPa/s leaves Kt 1.5 % high behind a 0.5 s
        low-pass, and the filter reads the tyre's excess force as a 1.4 % stiffer soil at 7
        times its sigma (bench/bench_estimator.py, the deflation row).
        """
        self._settle()
        tyre = self._config.tyre
        y, tau = float(pressure_kpa), self._config.pressure_input_lag_s
        rate = 0.0
        if self._pressure_input is not None and self._time_s > self._pressure_input[1]:
            rate = (y - self._pressure_input[0]) / (self._time_s - self._pressure_input[1])
        self._pressure_input = (y, self._time_s)
        p = min(max(y + tau * rate, tyre.pressure_min_kpa), tyre.pressure_max_kpa)
        if abs(p - self._pressure_kpa) > 1e-9:
            self._pressure_kpa = p
            theta_before = math.log(self.model.nominal_stiffness)
            self._set_priors()
            self._pressure_moved(math.log(self.model.nominal_stiffness) - theta_before)

    def _pressure_moved(self, d_theta_nominal):
        """K_soil follows the contact patch (doc/model.md §3): shift ln K by the nominal
        profile's change at the new pressure and widen its variance by the spread of that
        change over the soils (``pressure_stiffness_spread`` times it: the soil's own n is
        not the nominal's, doc/estimator.md "Honest uncertainties")."""
        ekf = self._ekf
        ekf.x[6] += d_theta_nominal
        ekf.P[6, 6] += (self._config.pressure_stiffness_spread * d_theta_nominal) ** 2

    def _set_priors(self):
        #: The augmented model at the current configuration and tyre pressure.
        self.model = AugmentedModel(self._config, self._pressure_kpa, self.counters)
        self._noise_changed()

    def _noise_changed(self):
        """Forget what depends on the noise model: Q per step length, R per sensor."""
        self._q_cache = {}
        noise = self._config.noise
        self._r = {(sensor, dim): noise.r(sensor)[:dim, :dim] for sensor in H
                   for dim in (1, 2)}
        self._joint = {}

    # -- state ---------------------------------------------------------------------------
    def reset(self, wheel=None, deflection=None, load_n=None, reason=None):
        """(Re-)initialise: positions from measurements if given, else the nominal statics.

        ``wheel`` / ``deflection`` are [position, (velocity)]; with both, Zs = Zw - delta, Zss
        takes the prior split (Zss = f Zs) and K_soil = F / Zs if the sinkage is at least
        1 mm, else the prior stiffness. ``reason`` (if given) is counted as a
        re-initialisation.
        """
        cfg = self._config
        k0 = cfg.initial_stiffness_n_per_m or self.model.nominal_stiffness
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
            x[:6] = [zs + load / self.model.nominal_elements.kt, zs, zss, 0.0, 0.0, 0.0]
            pos_sigma = np.full(3, cfg.initial_position_sigma_m)
        x[6] = math.log(k0)
        x[7] = 0.0
        self._pending = None
        sig = np.concatenate([pos_sigma, np.full(3, cfg.initial_velocity_sigma_mps),
                              [cfg.initial_log_stiffness_sigma, cfg.initial_log_mass_sigma]])
        self._ekf.x = x
        self._ekf.P = np.diag(sig ** 2)
        self.model.clear_cache()
        self._health.reset()
        self.last_update = None
        self.valid = True
        if reason is not None:
            self.reinit_reasons[reason] = self.reinit_reasons.get(reason, 0) + 1

    def _reinitialise(self, reason):
        """Re-initialise on the latest accepted measurements and the latest load."""
        last = self._last_z
        self.reset(last.get('wheel'), last.get('deflection'), self._last_load, reason=reason)

    def inflate(self):
        """Keep the state, reset the covariance to the initial one (no correlations).

        Used when the innovations say the model changed (a run of gated updates): the
        mechanical states re-converge on the next measurements and ln K on the dynamics.
        """
        self._settle()
        cfg = self._config
        sig = np.concatenate([np.full(3, cfg.initial_position_sigma_m),
                              np.full(3, cfg.initial_velocity_sigma_mps),
                              [cfg.initial_log_stiffness_sigma, cfg.initial_log_mass_sigma]])
        self._ekf.P = np.diag(sig ** 2)
        self._health.reopen()

    def snapshot(self):
        """The filter's state at this moment, for :meth:`restore` (a re-run from a late
        measurement's time): mean, covariance, the health and the last measurements.
        Counters and re-initialisation reasons are not part of it (they count events,
        re-runs included)."""
        self._settle()
        ekf = self._ekf
        return (ekf.x.copy(), ekf.P.copy(), self._steps, self._last_load, dict(self._last_z),
                self.valid, self._health.snapshot(), self._unloaded, self._time_s,
                self._pressure_input)

    def restore(self, snap):
        """Go back to a :meth:`snapshot` (the model, noise and gating stay the current)."""
        (x, p, self._steps, self._last_load, last_z, self.valid, health, self._unloaded,
         self._time_s, self._pressure_input) = snap
        self._pending = None
        self._ekf.x, self._ekf.P = x.copy(), p.copy()
        self._last_z = dict(last_z)
        self._health.restore(health)

    @property
    def x(self):
        """Filter state [Zw, Zs, Zss, Zw', Zs', Zss', ln K, ln mass scale] (copy)."""
        self._settle()
        return self._ekf.x.copy()

    @property
    def P(self):
        """State covariance (copy)."""
        self._settle()
        return self._ekf.P.copy()

    @property
    def elements(self):
        """The model elements in use, with the current stiffness and mass estimates."""
        self._settle()
        return self.model.elements(self._ekf.x[6], self._ekf.x[7])

    @property
    def q_scale(self):
        """Covariance-matching factor on the wheel and soil acceleration noise (1: none)."""
        return self._health.q_scale

    @property
    def nis_state(self):
        """Verdict of the last NIS window: 'ok', 'low' (over-conservative) or 'high'."""
        return self._health.nis_state

    @property
    def last_nis_window_mean(self):
        """Mean NIS (2 dof) of the last complete window (nan before the first)."""
        return self._health.last_nis_window_mean

    def estimate(self):
        """Sinkage, deflection, stiffness and the state with standard deviations."""
        self._settle()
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
    def _propagate(self, u):
        # filterpy calls this from predict(); self._next holds f(x, u) computed with F.
        self._ekf.x = self._next

    def predict(self, dt, load_n, force_n=0.0, contact=True):
        """Advance the filter by dt (s) with the load F and actuator force fa held (N);
        ``contact`` False: the airborne model (no tyre and no actuator force)."""
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ParameterError(f'SoilStiffnessEKF.predict: dt = {dt}; expected dt > 0')
        self._settle()
        # Step lengths are quantised to DT_QUANTUM_S (at least one quantum) so that a jittery
        # stamp sequence reuses a few cached exact discretisations instead of computing one
        # per step; the timing error (<= half a quantum, 50 us) moves the state by less than
        # 0.05 mm at 1 m/s, a tenth of the position noise.
        dt = max(round(dt / DT_QUANTUM_S), 1) * DT_QUANTUM_S
        load_n, force_n = float(load_n), float(force_n)
        if not (math.isfinite(load_n) and math.isfinite(force_n)):
            raise ParameterError(f'SoilStiffnessEKF.predict: inputs {[load_n, force_n]} are '
                                 'not finite')
        u = np.array([load_n, force_n])
        self._last_load = load_n
        # Unloaded, the soil's stiffness leaves no trace in the measurements (the sinkage
        # F/K is nil); the load sensor's noise, taken as a load by the model, would
        # otherwise be read as information on K (doc/estimator.md "Honest uncertainties").
        self._unloaded = abs(load_n) < self._config.unloaded_fraction * \
            self._config.nominal_load_n
        x = self._ekf.x
        theta, mu = x[6].item(), x[7].item()        # plain floats: cheaper arithmetic
        xm = x[:6]
        # Ad, f(x, u) = Ad x + Bd u and the Jacobian's ln K and mu columns (transition's
        # matrices applied to x and u, core/estimator_model.py).
        ad, fx, jac_theta, jac_mu = self.model.propagate(dt, theta, mu, contact, xm, u)
        jac = _EYE.copy()
        jac[:6, :6] = ad
        jac[:6, 6] = jac_theta
        jac[:6, 7] = jac_mu
        nxt = x.copy()
        nxt[:6] = fx
        self._next = nxt
        self._ekf.F = jac
        q = self._process_noise(dt, contact)
        rel = self._config.dynamics_rel_sigma
        if rel > 0.0:
            acc = self.model.soil_acceleration(xm, u, theta, mu, contact)
            q = _add_motion_noise(q, acc, rel, dt, self._config.dynamics_correlation_s)
        p_tt = self._ekf.P[6, 6]
        floor = self._unidentified_variance(load_n, theta)
        if p_tt > SECOND_ORDER_VARIANCE and not floor:
            # Second-order EKF term (Athans, Wishner & Bertolini 1968; Bar-Shalom et al. 2001
            # sec. 10.3) of the scalar parameter ln K: the transition's curvature in it,
            # f_tt = d2(Ad x + Bd u)/dtheta2, adds the variance of f_tt dtheta^2 / 2,
            # f_tt f_tt^T P_tt^2 / 2. Large while ln K is far from known (a new soil), nil
            # once it is. Measured on dense sand (K 12.6 times the prior), 3 s run: it
            # halves the samples above the NEES bound after the load step (12.8 -> 6.2 %);
            # the rest is the first-order linearisation's (doc/estimator.md).
            d2a, d2b = self.model.second_derivative(dt, theta, mu, contact)
            f_tt = d2a @ xm + d2b @ u
            q = q.copy()
            q[:6, :6] += 0.5 * np.outer(f_tt, f_tt) * p_tt * p_tt
        if floor > p_tt:
            q = q.copy()
            q[6, 6] += floor - p_tt
            self._count('stiffness_unidentified')
        self._ekf.Q = q
        self._ekf.predict(u)
        self._steps += 1
        self._time_s += dt
        self._check_health()

    def _unidentified_variance(self, load_n, theta):
        """The least variance of ln K while the sinkage it predicts, F / K, is below
        IDENTIFIABLE_SINKAGE_M (0 otherwise, and unloaded): (sigma_raw / (F / K))^2, capped at
        ``unidentified_log_stiffness_sigma`` squared. sigma_raw is one sample's noise of the
        raw sinkage Zw - delta. Where the sinkage is under the sensor noise every stiffer soil
        explains the measurements as well (the likelihood of ln K is flat above a bound), but
        the EKF keeps the information it gathered while ln K, and with it dZs/dln K = -Zs,
        was lower: on Wong's heavy clay ln K stopped 12 below the truth with sigma 0.02 and
        the sinkage 0.4 mm off at 3.6 of its sigma (doc/estimator.md "Honest
        uncertainties"). The floor lets the measurements push ln K up to where the
        predicted sinkage is within the noise of nil, and keeps its sigma a bound's, not a
        measurement's."""
        cap = self._config.unidentified_log_stiffness_sigma
        if cap <= 0.0 or self._unloaded:
            return 0.0
        sinkage = abs(load_n) * math.exp(-theta)
        if sinkage >= IDENTIFIABLE_SINKAGE_M:
            return 0.0
        noise = self._config.noise
        raw = math.hypot(noise.wheel_position_m, noise.deflection_m)
        return cap * cap if raw >= cap * sinkage else (raw / sinkage) ** 2

    def _process_noise(self, dt, contact=True):
        """Q over dt, cached per (dt, q_scale) and the model's reference discretisation:
        Q takes the input matrix Bd of the cached discretisation (refreshed when ln K or the
        mass scale has moved by ``refresh_tolerance``), not its first-order correction, so it
        is exact at the reference and within O(refresh_tolerance) = 1 % of the load and force
        terms in between - a noise model, not a state."""
        bd = self.model.reference_bd(dt, contact)
        cfg = self._config
        # The white accelerations stand for a model not yet matched to the soil: once ln K
        # is known (sigma below mass_learning_sigma) the model of a soil at rest is exact
        # (Zs = F/K; the masses and dampers leave no trace) and they are scaled by
        # rest_accel_fraction (the motion's own error is dynamics_rel_sigma's).
        rest = self._ekf.P[6, 6] <= cfg.mass_learning_sigma ** 2
        key = (dt, contact, self._health.q_scale, rest)
        hit = self._q_cache.get(key)
        if hit is None or hit[0] is not bd:
            if len(self._q_cache) >= 32:
                self._q_cache.clear()
            hit = self._q_cache[key] = (bd, process_noise(
                dt, bd, cfg.noise, self._health.q_scale,
                cfg.rest_accel_fraction ** 2 if rest else 1.0))
        return hit[1]

    def _check_health(self):
        """Symmetrise P, check it is positive definite, the state finite and K plausible;
        re-initialise on the latest measurements if not, clamp K and the mass scale."""
        ekf = self._ekf
        ekf.P = _symmetric(ekf.P)
        reason = state_problem(ekf.x, ekf.P)
        if reason is None:
            for key in clamp_parameters(ekf.x, self._config):
                self._count(key)
        else:
            self._count(reason)
            self._reinitialise(reason)

    # -- update --------------------------------------------------------------------------
    def _count(self, key):
        self.counters[key] = self.counters.get(key, 0) + 1

    def _nis_diverged(self):
        self._settle()
        self._count('divergence_nis')
        self._reinitialise('nis_divergence')

    def update(self, sensor, z):
        """Update with a measurement [position] or [position, velocity] of ``sensor``.

        Non-finite or impossible values and outliers (NIS above the gate) are rejected
        without touching the state; a run of ``max_consecutive_rejections`` gated updates
        re-initialises the filter from the measurement.

        With :attr:`joint_updates` an accepted update is held back until the next call:
        when that is the other sensor's measurement of the same stamp (no predict between)
        the two go into filterpy as one stacked update, which is the same update as two in
        turn (a linear H, independent sensor noises; the same x and P to rounding) at the
        cost of one. Everything the second update decides on is taken as the update in turn
        would take it, on the state after the first (computed from its gain): its
        innovation and NIS (conditional on the first), its gate and how it treats ln K and
        the mass scale; when any of these would differ, or the first update would clamp,
        the first is applied on its own and the second follows it. Any read of the state,
        prediction or reset applies a held update first, so nothing outside this class can
        tell the difference.
        """
        if sensor not in H:
            raise ParameterError(f'SoilStiffnessEKF.update: sensor = {sensor!r}; '
                                 f'expected one of {SENSORS}')
        z = np.asarray(z, dtype=float).ravel()
        dim = z.size
        if dim not in (1, 2):
            self._count('wrong_length')
            return self._result(False, 'wrong_length', np.full(2, np.nan), dim)
        values = z.tolist()
        if not all(map(math.isfinite, values)):
            self._count('non_finite')
            return self._result(False, 'non_finite', np.full(dim, np.nan), dim)
        if not (POSITION_LIMIT_M[0] <= values[0] <= POSITION_LIMIT_M[1]) or (
                dim == 2 and abs(values[1]) > VELOCITY_LIMIT_MPS):
            self._count('impossible')
            return self._result(False, 'impossible', np.full(dim, np.nan), dim)
        r = self._r[sensor, dim]
        pending = self._pending
        if pending is not None:
            if pending[0] != sensor:
                result = self._update_joint(sensor, z, values, dim, r)
                if result is not None:
                    return result
            self._settle()
        ekf = self._ekf
        # z - H x and H P H^T + R in plain floats (the same numbers as the matrix products;
        # filterpy's update computes its own).
        y, rows = _innovation(sensor, values, ekf.x.tolist())
        s = _innovation_covariance(rows, ekf.P, r)
        nis = _nis(y, s)
        gating = self._config.gating
        forced = False
        if not nis <= self._gate(gating, dim):
            self._count('gated')
            verdict, diverged = self._health.gate(sensor, nis, dim, self._steps, gating)
            if diverged:
                self._nis_diverged()
            if verdict == 'gated':
                return self._result(False, 'gated', y, dim, nis)
            # Not an outlier but a model change (a terrain change): open the covariance
            # and take this measurement.
            self._count('model_change')
            self.reinit_reasons['persistent_rejection'] = \
                self.reinit_reasons.get('persistent_rejection', 0) + 1
            self.inflate()
            forced = True
        self._health.accept(sensor)
        p = ekf.P
        kind = self._parameters(p[6, 6].item(), ekf.x[4].item(), p[4, 4].item())
        if kind is not None:
            self._count(_PARAMETER_COUNTERS[kind])
        if kind == 'held':
            # ln K and the mass scale held (consider parameters, as mu below): after a
            # phase the model does not describe (a touch-down), its transient must not be
            # read as a soil change.
            p[6:, :6] = 0.0
            p[:6, 6:] = 0.0
        elif kind == 'considered':
            # While K is still uncertain, mu is a "consider" parameter (Schmidt): its
            # uncertainty widens the prediction through the Jacobian but the update does not
            # move it (zero cross-covariance, hence zero gain). Otherwise a stiffness error
            # early in a transient is explained as a mass error (a slower response) and mu
            # runs away. So it is while the soil is at rest (its estimated velocity within
            # mass_learning_motion of its sigma): the masses leave no trace in a soil at rest,
            # and mu learned from the noise of the inputs and of the state drifted, on the
            # nominal soil itself (true mu 0), to -1.4 +- 0.25 in 6 s (doc/estimator.md).
            p[7, :7] = 0.0
            p[:7, 7] = 0.0
        deferred = not forced and self.joint_updates and \
            self._defer(sensor, z, dim, r, y, s, kind)
        if not deferred:
            h_jacobian, hx = _H_FUNCS[sensor, dim]
            ekf.update(z, h_jacobian, hx, R=r)
        self._last_z[sensor] = z
        if not forced and self._health.record(nis, dim, gating):
            self._nis_diverged()
        elif not deferred:
            self._after_update()
        self._count('updates')
        if forced:
            return self._result(True, 'model_change', y, dim, nis)
        return self._result(True, 'ok', y, dim, nis)

    def _parameters(self, p_tt, v_soil, p_vv):
        """How an update treats ln K and the mass scale, from the variance of ln K (p_tt)
        and the soil's velocity estimate with its variance: ``'held'`` (both: the
        ``hold_parameters`` flag, or unloaded), ``'considered'`` (the mass scale: while
        ln K is uncertain or the soil is at rest, see :meth:`update`) or None."""
        cfg = self._config
        if self.hold_parameters or self._unloaded:
            return 'held'
        k = cfg.mass_learning_motion
        if p_tt > cfg.mass_learning_sigma ** 2 or (
                k > 0.0 and not v_soil * v_soil > k * k * p_vv):
            return 'considered'
        return None

    def _after_update(self):
        """Symmetrise P's rounding (Joseph form keeps it positive semi-definite; the full
        health check, finite, Cholesky and range, is the next predict's) and clamp the
        parameters: an update near the gate can move ln K past its range as a prediction
        can (found by test/core/test_properties.py)."""
        ekf = self._ekf
        ekf.P = _symmetric(ekf.P)
        for key in clamp_parameters(ekf.x, self._config):
            self._count(key)

    def _defer(self, sensor, z, dim, r, y, s, kind):
        """Hold an accepted update back (:meth:`update`) with what the other sensor's
        update needs: the gain K = P H^T S^-1 (S as ``s``, its closed-form inverse) and the
        state after it; False, and nothing held, if that state would be clamped."""
        ekf = self._ekf
        pht = ekf.P @ _H_ROWS_T[sensor, dim]
        if dim == 1:
            s_inv = np.array([[1.0 / s[0]]])
        else:
            a, b, d = s
            det = a * d - b * b         # > 0: the gate passed a finite NIS (_nis)
            s_inv = np.array([[d / det, -b / det], [-b / det, a / det]])
        gain = pht @ s_inv
        x_after = ekf.x + gain @ np.array(y)
        if clamp_parameters(x_after, self._config):
            return False
        # As plain floats: the other sensor's update reads a few of them (_update_joint).
        self._pending = (sensor, z, dim, r, kind, pht.tolist(), gain.tolist(),
                         x_after.tolist())
        return True

    def _settle(self):
        """Apply a held update on its own (what :meth:`update` did not pair)."""
        pending = self._pending
        if pending is None:
            return
        self._pending = None
        sensor, z, dim, r = pending[:4]
        h_jacobian, hx = _H_FUNCS[sensor, dim]
        self._ekf.update(z, h_jacobian, hx, R=r)
        self._after_update()

    def _update_joint(self, sensor, z, values, dim, r):
        """The other sensor's measurement after a held update: both in one stacked update
        if this one would be taken as it is in turn (:meth:`update`); its result, or None
        (nothing changed: the caller applies the held update and then this one)."""
        first, z_first, dim_first, r_first, kind_first, pht, gain, x_after = self._pending
        ekf = self._ekf
        p = ekf.P
        # The innovation and its covariance on the state after the first update:
        # z - H x+ and H P+ H^T + R with P+ = P - K S K^T = P - K (P H1^T)^T.
        y, rows = _innovation(sensor, values, x_after)
        hk, hp = _select(gain, rows), _select(pht, rows)
        c = [[_dot(u, v) for v in hp] for u in hk]          # H2 K S K^T H2^T
        s = _innovation_covariance(rows, p, r)
        s = [s[0] - c[0][0]] if dim == 1 else [s[0] - c[0][0], s[1] - c[0][1], s[2] - c[1][1]]
        nis = _nis(y, s)
        gating = self._config.gating
        if not nis <= self._gate(gating, dim):
            return None
        kind = self._parameters(p[6, 6].item() - _dot(gain[6], pht[6]), x_after[4],
                                p[4, 4].item() - _dot(gain[4], pht[4]))
        # The first update's zeros in P are already there (held: rows 6, 7 against the
        # states; considered: row 7); they stay zero through it, so the second update in
        # turn would make the same zeros (or none, when the first considered mu).
        if kind != kind_first and not (kind is None and kind_first == 'considered'):
            return None
        if kind is not None:
            self._count(_PARAMETER_COUNTERS[kind])
        self._pending = None
        self._health.accept(sensor)
        h_jacobian, hx, r_joint = self._joint_terms(first, dim_first, sensor, dim)
        ekf.update(np.concatenate((z_first, z)), h_jacobian, hx, R=r_joint)
        self._last_z[sensor] = z
        if self._health.record(nis, dim, gating):
            self._nis_diverged()
        else:
            self._after_update()
        self._count('updates')
        self._count('joint_updates')
        return self._result(True, 'ok', y, dim, nis)

    def _joint_terms(self, first, dim_first, second, dim_second):
        """filterpy's callbacks (HJacobian, Hx) and R of a stacked update of two sensors'
        measurements (R block-diagonal: their noises are independent), once per noise
        model."""
        key = (first, dim_first, second, dim_second)
        terms = self._joint.get(key)
        if terms is None:
            h = np.vstack((_H_ROWS[first, dim_first], _H_ROWS[second, dim_second]))
            r = np.zeros((dim_first + dim_second,) * 2)
            r[:dim_first, :dim_first] = self._r[first, dim_first]
            r[dim_first:, dim_first:] = self._r[second, dim_second]
            terms = self._joint[key] = ((lambda _x: h), (lambda s_: h @ s_), r)
        return terms

    def _gate(self, gating, dim):
        """The gate of a ``dim``-dimensional update (Gating.threshold: a chi-square quantile
        for 1-D), once per gating settings."""
        cache = self._gates
        if cache[0] is not gating:
            cache = self._gates = (gating, {})
        threshold = cache[1].get(dim)
        if threshold is None:
            threshold = cache[1][dim] = gating.threshold(dim)
        return threshold

    def _result(self, accepted, reason, y, dim, nis=math.nan):
        res = UpdateResult(accepted=accepted, reason=reason, nis=float(nis), dof=dim,
                           innovation=np.asarray(y, dtype=float))
        self.last_update = res
        return res
