"""The estimator's augmented model: the three-mass model with K_soil and the soil-mass scale in
the state, its exact zero-order-hold discretisation and its process noise.

State (8): [Zw, Zs, Zss, Zw', Zs', Zss', theta, mu] with theta = ln K_soil (the series soil
stiffness 1/(1/Ks + 1/Kss)) and mu = ln of a scale factor on the soil masses (Ms, Mss ->
e^mu Ms, e^mu Mss). Inputs u = [F, fa] (N), held over a step. The split fraction f
(1/Kss = f / K_soil), Cs and the ratio Ms : Mss are priors from the soil identification of a
nominal profile at the tyre pressure (core.soil.identify); Kt, Ct from the tyre model.
"""

import math

import numpy as np
from scipy.linalg import expm

from .model import INPUT_FORCES
from .soil import identify

#: Names of the filter state components, in order.
STATE_NAMES = ('wheel_m', 'soil_m', 'subsoil_m', 'wheel_mps', 'soil_mps', 'subsoil_mps',
               'log_soil_stiffness', 'log_soil_mass_scale')
NX = len(STATE_NAMES)
#: Sensors the filter updates with and their measurement rows (position, velocity).
SENSORS = ('wheel', 'deflection')
H = {
    'wheel': np.array([[1.0, 0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, 0, 0, 0, 0]]),
    'deflection': np.array([[1.0, -1.0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, -1.0, 0, 0, 0]]),
}
#: Prediction step lengths are rounded to this (s).
DT_QUANTUM_S = 1e-4
#: Step lengths whose discretisation is kept (0.1 ms quanta: 6.4 ms of distinct steps).
CACHE_STEPS = 64
#: Plausible measurement ranges (m, m/s): a value outside is 'impossible', not an outlier.
POSITION_LIMIT_M = (-0.5, 2.0)
VELOCITY_LIMIT_MPS = 20.0


class AugmentedModel:
    """A(theta, mu), B(mu) of the augmented state at one tyre pressure, and their exact ZOH.

    Built from an :class:`~tyre_soil_ros.core.estimator_config.EstimatorConfig` and the tyre
    pressure (kPa) at which the priors are identified; ``counters`` is the dict the
    discretisations are counted in (``'discretisations'``).
    """

    def __init__(self, config, pressure_kpa, counters):
        self._counters = counters
        self._tolerance = config.refresh_tolerance
        ident = identify(config.soil, config.tyre, pressure_kpa, config.nominal_load_n,
                         config.options)
        e = ident.elements
        #: The identified model elements (nominal stiffness and masses).
        self.nominal_elements = e
        #: K_soil of the nominal profile at this pressure (N/m).
        self.nominal_stiffness = ident.soil_stiffness_n_per_m
        f = config.options.subsoil_compliance_fraction
        # Ks = K/(1 - f), Kss = K/f: both proportional to K = exp(theta).
        self._ks_per_k, self._kss_per_k = 1.0 / (1.0 - f), 1.0 / f
        #: contact -> (Aw, As0, As1, Bw, Bs): in contact, and airborne (no tyre force and no
        #: actuator force: core/plant.py's unilateral contact).
        self._parts = {contact: self._matrices(e, contact) for contact in (True, False)}
        #: contact -> the soil's two acceleration rows of As0 and As1 stacked (4 x 6), and
        #: of Bs (2 x 2): what soil_acceleration reads.
        self._soil_rows = {contact: (np.ascontiguousarray(np.vstack((as0[4:], as1[4:]))),
                                     np.ascontiguousarray(bs[4:]))
                           for contact, (_aw, as0, as1, _bw, bs) in self._parts.items()}
        self._cache = None

    def _matrices(self, e, contact):
        kt_, ct_ = (e.kt, e.ct) if contact else (0.0, 0.0)
        c = np.array([[ct_, -ct_, 0.0], [-ct_, ct_ + e.cs, -e.cs],
                      [0.0, -e.cs, e.cs + e.css]])
        kt = np.array([[kt_, -kt_, 0.0], [-kt_, kt_, 0.0], [0.0, 0.0, 0.0]])
        ks = np.array([[0.0, 0.0, 0.0], [0.0, self._ks_per_k, -self._ks_per_k],
                       [0.0, -self._ks_per_k, self._ks_per_k + self._kss_per_k]])
        # core.model.state_matrices with Ks, Kss = K/(1-f), K/f and Ms, Mss scaled by e^mu:
        # A(theta, mu) = Aw + e^-mu (As0 + e^theta As1), B = Bw + e^-mu Bs, where the
        # w parts hold the kinematic rows and the wheel's equation, the s parts the soil's.
        minv = np.array([1.0 / e.mw, 1.0 / e.ms, 1.0 / e.mss])
        aw = np.zeros((6, 6))
        aw[:3, 3:] = np.eye(3)
        as0 = np.zeros((6, 6))
        as1 = np.zeros((6, 6))
        lower0 = np.hstack([-minv[:, None] * kt, -minv[:, None] * c])
        lower1 = np.hstack([-minv[:, None] * ks, np.zeros((3, 3))])
        aw[3, :] = lower0[0]
        as0[4:, :] = lower0[1:]
        as1[4:, :] = lower1[1:]
        forces = INPUT_FORCES.copy()
        if not contact:
            forces[:, 1] = 0.0          # the actuator acts through the tyre
        b = minv[:, None] * forces
        bw = np.zeros((6, 2))
        bw[3] = b[0]
        bs = np.zeros((6, 2))
        bs[4:] = b[1:]
        return aw, as0, as1, bw, bs

    def clear_cache(self):
        """Forget the cached discretisations (at a re-initialisation)."""
        self._cache = None

    def elements(self, theta, mu):
        """The model elements with K_soil = e^theta and the soil masses scaled by e^mu."""
        k, m = math.exp(theta), math.exp(mu)
        e = self.nominal_elements
        return e.replace(ks=k * self._ks_per_k, kss=k * self._kss_per_k, ms=m * e.ms,
                         mss=m * e.mss)

    def zoh(self, dt, theta, mu, contact=True):
        """Exact ZOH of (A(theta, mu), B(mu)): expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]
        (``contact`` False: the airborne model)."""
        aw, as0, as1, bw, bs = self._parts[contact]
        k, em = math.exp(theta), math.exp(-mu)
        m = np.zeros((8, 8))
        m[:6, :6] = (aw + em * (as0 + k * as1)) * dt
        m[:6, 6:] = (bw + em * bs) * dt
        return expm(m)[:6]

    def soil_acceleration(self, x, u, theta, mu, contact=True):
        """The soil's and the sub-soil's accelerations (Zs'', Zss'', floats) of the model at
        the mechanical state x (6) and the inputs u: their rows of A(theta, mu) x + B(mu) u
        (no discretisation), e^-mu ((As0 + e^theta As1) x + Bs u): the wheel's parts Aw, Bw
        have no soil rows."""
        m, bs = self._soil_rows[contact]
        v = (m @ x).tolist()
        w = (bs @ u).tolist()
        em, k = math.exp(-mu), math.exp(theta)
        return em * (v[0] + k * v[2] + w[0]), em * (v[1] + k * v[3] + w[1])

    def second_derivative(self, dt, theta, mu, contact=True):
        """(d2Ad/dtheta2, d2Bd/dtheta2) at (theta, mu): central differences of the exact ZOH
        (step 0.01, error 1e-4 relative). For the second-order term of the prediction
        (``SoilStiffnessEKF.predict``), needed only while ln K is uncertain (the first tenths
        of a second on a new soil), so not cached: a re-run from a late measurement repeats
        it exactly."""
        h = 1e-2
        d2 = (self.zoh(dt, theta + h, mu, contact) - 2.0 * self.zoh(dt, theta, mu, contact)
              + self.zoh(dt, theta - h, mu, contact)) / (h * h)
        self._counters['second_order_steps'] = self._counters.get('second_order_steps', 0) + 1
        return d2[:, :6], d2[:, 6:]

    def reference_bd(self, dt, contact=True):
        """Bd of the cached discretisation of step dt (at its reference theta, mu; call after
        :meth:`transition` for that dt): the same array object until it is refreshed."""
        return self._cache[dt if contact else (dt, False)][4]

    def transition(self, dt, theta, mu, contact=True):
        """(Ad, Bd, dAd/dtheta, dBd/dtheta, dAd/dmu, dBd/dmu) at (theta, mu), cached.

        The exact ZOH matrices (the discretisation of core.model) are computed at a frozen
        (theta_c, mu_c) with their derivatives (forward differences of the exact ZOH with a
        step of 1e-5, three 8x8 matrix exponentials: measured nine times cheaper than the
        exact Frechet derivative from one 24x24 block exponential, and accurate to 1e-5
        relative) and refreshed when theta or mu has moved by more than
        ``refresh_tolerance``; in between they are corrected to first order, so the
        transition is continuous in the parameters. One entry is kept per step length (a
        few: stamps on a jittery clock give many distinct dt, see ``SoilStiffnessEKF.predict``;
        at most ``CACHE_STEPS``, the oldest dropped first).
        """
        c = self._entry(dt, theta, mu, contact)
        _, theta_c, mu_c, ad, bd, dad_t, dbd_t, dad_m, dbd_m = c[:9]
        d_t, d_m = theta - theta_c, mu - mu_c
        return (ad + d_t * dad_t + d_m * dad_m, bd + d_t * dbd_t + d_m * dbd_m,
                dad_t, dbd_t, dad_m, dbd_m)

    def propagate(self, dt, theta, mu, contact, x, u):
        """What a prediction needs of :meth:`transition` at the mechanical state x (6) and
        inputs u: (Ad, Ad x + Bd u, dAd/dtheta x + dBd/dtheta u, dAd/dmu x + dBd/dmu u), the
        same numbers in fewer array operations: the cached [Ad Bd] and its two derivatives
        are one 18 x 8 matrix, corrected in its first six rows and applied to x and u at once.
        Ad is a view, valid until the next call."""
        c = self._entry(dt, theta, mu, contact)
        theta_c, mu_c, base, work = c[1], c[2], c[9], c[10]
        d_t, d_m = theta - theta_c, mu - mu_c
        work[:6] = base[:6] + d_t * base[6:12] + d_m * base[12:]
        r = work[:, :6] @ x + work[:, 6:] @ u
        return work[:6, :6], r[:6], r[6:12], r[12:]

    def _entry(self, dt, theta, mu, contact):
        """The cache entry of step dt at (theta, mu), refreshed past ``refresh_tolerance``:
        (dt, theta_c, mu_c, Ad, Bd, dAd/dtheta, dBd/dtheta, dAd/dmu, dBd/dmu, stacked
        [Ad Bd; derivatives] (18 x 8), its working copy)."""
        if self._cache is None:
            self._cache = {}
        key = dt if contact else (dt, False)
        c = self._cache.get(key)
        tol = self._tolerance
        if c is None or abs(theta - c[1]) > tol or abs(mu - c[2]) > tol:
            if c is None and len(self._cache) >= CACHE_STEPS:
                # The oldest step length goes (dicts keep insertion order), not all of them:
                # a 1 kHz stream on a loaded machine's clock has more than a few distinct
                # (quantised) steps, and clearing all re-computed each one (measured with
                # py-spy on the 1 kHz loop: 8.5 % of the node in expm).
                del self._cache[next(iter(self._cache))]
            h = 1e-5
            phi = self.zoh(dt, theta, mu, contact)
            d_theta = (self.zoh(dt, theta + h, mu, contact) - phi) / h
            d_mu = (self.zoh(dt, theta, mu + h, contact) - phi) / h
            base = np.vstack([phi, d_theta, d_mu])
            c = self._cache[key] = (dt, theta, mu, phi[:, :6], phi[:, 6:], d_theta[:, :6],
                                    d_theta[:, 6:], d_mu[:, :6], d_mu[:, 6:], base, base.copy())
            self._counters['discretisations'] = self._counters.get('discretisations', 0) + 1
        return c


def process_noise(dt, bd, noise, q_scale, accel_scale=1.0):
    """Q over a step of dt (s): load and force noise through Bd, white acceleration on each
    mass (all three scaled by ``accel_scale``, the wheel's and soil's also by ``q_scale``),
    random walks on ln K and mu."""
    n = noise
    q = np.zeros((NX, NX))
    b_load, b_force = bd[:, 0], bd[:, 1]
    q[:6, :6] = (np.outer(b_load, b_load) * n.load_noise_n ** 2
                 + np.outer(b_force, b_force) * n.force_noise_n ** 2)
    # Covariance matching (Mehra 1972): while the innovations are larger than the filter
    # predicts, the acceleration noise is scaled up so the measured states follow the
    # measurements instead of a model that is (for now) wrong.
    # The sub-soil mass is not measured: noise on it would let Zss absorb a wrong
    # stiffness (Zs = F/Ks + Zss), so it gets its own, unscaled density.
    for i, qa in enumerate((n.accel_noise ** 2 * q_scale * accel_scale,
                            n.accel_noise ** 2 * q_scale * accel_scale,
                            n.subsoil_accel_noise ** 2 * accel_scale)):
        # Discrete white-noise acceleration: [[dt^3/3, dt^2/2], [dt^2/2, dt]] qa.
        q[i, i] += qa * dt ** 3 / 3.0
        q[i, i + 3] += qa * dt ** 2 / 2.0
        q[i + 3, i] += qa * dt ** 2 / 2.0
        q[i + 3, i + 3] += qa * dt
    q[6, 6] = n.stiffness_walk ** 2 * dt
    q[7, 7] = n.mass_walk ** 2 * dt
    return q
