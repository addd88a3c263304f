"""Settings of the soil-stiffness estimator: noise model, gating and the filter's priors.

:class:`Noise` and :class:`Gating` change at runtime (``SoilStiffnessEKF.set_noise`` /
``set_gating``); :class:`EstimatorConfig` holds them with the priors and the structural
settings. Their defaults are the defaults of the estimator node's parameters
(``schemas/estimator.py`` takes them from here).
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2

from .errors import ParameterError
from .params import check, Soil, Tyre
from .soil import identify, IdentificationOptions
from .soil_fit import LAW_SPREAD

#: A soil whose static sinkage is below this leaves K unidentifiable (about three sigmas of the
#: raw sinkage Zw - delta of two 0.5 mm sensors): left out of :func:`library_spread`.
IDENTIFIABLE_SINKAGE_M = 2e-3


@dataclass(frozen=True)
class Noise:
    """Noise model (standard deviations; runtime-changeable).

    Measurement noise: per-sample standard deviations of the sensors. Process noise:
    ``accel_noise`` is the spectral density of a white acceleration disturbance on each mass
    (m/s^2/sqrt(Hz), the model mismatch of a wheel at rest; the mismatch in motion is
    ``EstimatorConfig.dynamics_rel_sigma``'s), ``load_noise_n`` the noise of the measured load that
    drives the prediction (it enters as process noise through B), ``force_noise_n`` that of
    the actuator force input (the same way; default 50 N, the noise of the measured force that
    drives the estimator node's prediction; 0 for a force known exactly), ``stiffness_walk`` the
    random-walk density of ln K_soil (1/sqrt(s)), ``mass_walk`` that of the log mass scale.
    """

    wheel_position_m: float = 0.5e-3
    wheel_velocity_mps: float = 0.01
    deflection_m: float = 0.5e-3
    deflection_rate_mps: float = 0.01
    load_noise_n: float = 50.0
    force_noise_n: float = 50.0
    accel_noise: float = 0.1
    subsoil_accel_noise: float = 0.05
    stiffness_walk: float = 0.001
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
    adaptive_floor: float = 1.0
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

    The uncertainties the soil library implies (:func:`library_spread` of the shipped library
    around ``paper_loose_sand`` at the FEDA tyre's 276 kPa and 16 929 N: 1.51, 0.32, 0.69;
    test/core/test_estimator_nees.py checks the defaults cover them):

    * ``initial_log_stiffness_sigma`` (1.5): the RMS of ln K_soil / K_nominal over the
      library's passable soils with an identifiable sinkage;
    * ``dynamics_rel_sigma`` (0.32): the RMS spread of the priors the filter does not
      estimate, ln (Mss/Ms) and ln Css, each against the nominal's; the velocity change the
      model gives the soil and sub-soil masses in a step is taken as uncertain by that
      fraction of itself (process noise nil at rest, large in a transient);
    * ``pressure_stiffness_spread`` (0.69): the RMS of n_nominal / n - 1: when the tyre
      pressure moves, ln K is shifted by the nominal profile's change of its patch
      stiffness (doc/model.md §3, exponent 1/n) and its variance grows by this fraction of
      the shift, squared.

    * ``dynamics_correlation_s`` (2.5 ms): the time over which that error keeps its sign
      (assumption: half the 200 Hz sensor period, which gives the per-step noise the filter
      was measured with at 200 Hz); it makes the motion noise a density, so a faster sensor
      does not make the filter more confident of a model error it cannot see.

    ``unidentified_log_stiffness_sigma`` (0.25): while the sinkage the filter predicts,
    F / K, is below ``IDENTIFIABLE_SINKAGE_M``, the variance of ln K is kept at least
    (sigma_raw / (F / K))^2 up to this sigma squared (sigma_raw: one sample's noise of
    Zw - delta): the likelihood of ln K is flat above a bound there, and the first-order EKF
    would keep the information it gathered at a lower K (doc/estimator.md "Honest
    uncertainties"; 0: no floor). ``mass_learning_motion`` (3): the mass scale is learned
    only while the soil's estimated velocity exceeds this many of its sigmas (0: always).

    ``unloaded_fraction``: below this fraction of ``nominal_load_n`` the updates leave ln K
    and the mass scale as they are (a sinkage F/K of nil load says nothing on K).
    ``pressure_input_lag_s``: the time constant of the low-pass the pressure given to
    ``SoilStiffnessEKF.set_tyre_pressure`` went through (the node's
    ``pressure_time_constant_s``, same default); the filter inverts it.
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
    initial_log_stiffness_sigma: float = 1.5
    initial_log_mass_sigma: float = 0.7
    stiffness_min_n_per_m: float = 1e3
    stiffness_max_n_per_m: float = 1e10
    refresh_tolerance: float = 3e-3
    mass_scale_limit: float = 5.0
    mass_learning_sigma: float = 0.01
    unloaded_fraction: float = 0.1
    pressure_input_lag_s: float = 0.5
    dynamics_rel_sigma: float = 0.32
    dynamics_correlation_s: float = 0.0025
    pressure_stiffness_spread: float = LAW_SPREAD
    unidentified_log_stiffness_sigma: float = 0.25
    mass_learning_motion: float = 3.0
    rest_accel_fraction: float = 0.2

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
        check('EstimatorConfig', 'unloaded_fraction', self.unloaded_fraction, 0.0, 1.0)
        check('EstimatorConfig', 'pressure_input_lag_s', self.pressure_input_lag_s, 0.0, 100.0)
        check('EstimatorConfig', 'dynamics_rel_sigma', self.dynamics_rel_sigma, 0.0, 10.0)
        check('EstimatorConfig', 'dynamics_correlation_s', self.dynamics_correlation_s, 0.0,
              10.0)
        check('EstimatorConfig', 'pressure_stiffness_spread', self.pressure_stiffness_spread,
              0.0, 100.0)
        check('EstimatorConfig', 'unidentified_log_stiffness_sigma',
              self.unidentified_log_stiffness_sigma, 0.0, 10.0)
        check('EstimatorConfig', 'mass_learning_motion', self.mass_learning_motion, 0.0, 1e3)
        check('EstimatorConfig', 'rest_accel_fraction', self.rest_accel_fraction, 0.0, 1.0)
        if self.stiffness_min_n_per_m >= self.stiffness_max_n_per_m:
            raise ParameterError(
                f'EstimatorConfig.stiffness_min_n_per_m = {self.stiffness_min_n_per_m:g} must '
                f'be below stiffness_max_n_per_m = {self.stiffness_max_n_per_m:g}')

    def with_(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)


def library_spread(library, nominal, tyre=None, pressure_kpa=276.0, load_n=16_929.0,
                   options=IdentificationOptions()):
    """How far the soils of a library are from a nominal profile, as the filter sees them.

    Over the passable soils (Bekker sinkage below the tyre radius) whose static sinkage is
    at least :data:`IDENTIFIABLE_SINKAGE_M`, identified at the pressure and load: the RMS of
    ln K_soil / K_nominal (``'log_stiffness'``), of the priors the filter does not estimate,
    ln (Mss/Ms) and ln Css against the nominal's combined (``'dynamics'``), and of
    n_nominal / n - 1 (``'pressure_law'``). The defaults of :class:`EstimatorConfig` are
    these figures for the shipped library (see its docstring).
    """
    tyre = Tyre() if tyre is None else tyre
    nom = identify(nominal, tyre, pressure_kpa, load_n, options)
    e0 = nom.elements
    k, dyn, law = [], [], []
    for soil in library.values():
        ident = identify(soil, tyre, pressure_kpa, load_n, options)
        if not IDENTIFIABLE_SINKAGE_M <= ident.sinkage_m < tyre.radius_m:
            continue
        e = ident.elements
        k.append(np.log(ident.soil_stiffness_n_per_m / nom.soil_stiffness_n_per_m))
        ratio = np.log((e.mss / e.ms) / (e0.mss / e0.ms))
        css = np.log(e.css / e0.css) if e.css > 0.0 and e0.css > 0.0 else 0.0
        dyn.append(ratio ** 2 + css ** 2)
        law.append(nominal.n / soil.n - 1.0)
    if not k:
        raise ParameterError('library_spread: no passable soil with an identifiable sinkage')
    return {'log_stiffness': float(np.sqrt(np.mean(np.square(k)))),
            'dynamics': float(np.sqrt(np.mean(dyn))),
            'pressure_law': float(np.sqrt(np.mean(np.square(law)))),
            'soils': len(k)}
