"""Bekker k and n from (ground pressure, steady sinkage) pairs: the estimate the optimiser needs.

Bekker's pressure-sinkage law q = k z^n (Bekker 1960; k = kc/b + kphi) is a straight line in
log space. The sinkage is the noisy quantity (the pressure follows from the load and the
contact patch), so the regression is written with ln z as the response:

    ln z = alpha + beta ln q,   beta = 1/n,   alpha = -ln(k)/n                         (1)

with weights 1/sigma_ln_z^2, sigma_ln_z = sigma_z / z (first order). The ground pressure of a
sample is q = F / A(p, F): the contact area of the tyre at its measured pressure and load, by
the same chain as ``core.soil.identify`` (deflection F / Kt(p), chord length, A = b l), so a
fit made at one or two pressures predicts the steady sinkage at any other pressure:
z(p) = exp(alpha + beta ln q(p, F)).

:class:`SoilFit` keeps the weighted sufficient statistics of (1) (recursive least squares in
information form, O(1) per sample, an optional forgetting factor for a soil change).

**beta has a prior**: the nominal profile's 1/n with the standard deviation
``LAW_SPREAD / n_nominal`` (:data:`LAW_SPREAD`, the library's spread of pressure laws around the
nominal), alpha none. The estimate is the posterior (the regularised least squares of (1)):

* while the pressures seen span less than ``min_pressure_span_kpa`` (or with fewer than 3
  samples), beta is the prior's (n the nominal profile's, ``n_source`` 'nominal'): a slope
  from pressures that have not moved is noise, and a noisy ground pressure (the load cell's
  noise enters ln q but not the sinkage) would bias it towards 0;
* beyond that span, beta is the posterior of the samples and the prior. n is *identified*
  (``n_identified``, ``n_source`` 'fit') when its relative standard deviation is at most
  ``max_n_rel_sigma``; before that it is the same posterior, flagged (``n_source``
  'shrunk': the data's n pulled towards the nominal by the prior's weight). The consumer
  gets the best n there is either way, and one that moves continuously from the nominal to
  the data's as the pressure moves: a hard switch from the nominal n to the fitted one at a
  sigma threshold would leave a planner on the nominal's law until then (on the demo's
  second road the data's n was 0.80 +- 0.095, 12 %, for the whole segment, and the
  nominal 1.1 put the optimum at 190 kPa against the true 151 kPa).

Uncertainties: the covariance of (alpha, beta) is the posterior's, the data's information
scaled down by the reduced chi-square of the residuals when that exceeds 1 (the Birge ratio:
the samples scatter more than their stated sigma, e.g. correlated estimator errors), never
up; with the nominal n it is the prior's sigma of beta and the samples' of their mean ln z,
so a prediction's sigma grows with the distance in ln q from the samples either way.
sigma_k follows by first-order propagation, ln k = -alpha/beta: marginal once n is
identified, given n before (k is defined at z = 1 m, so an unidentified n makes its marginal
sigma meaningless).

A soil change: :meth:`SoilFit.deviation` is a new sample's distance from the fit's
prediction in standard deviations (the prediction's and the sample's); ``core.bekker_online``
starts a new fit on a run of samples that the current one does not explain.
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np

from .errors import ParameterError
from .params import check, FEDA, Soil, Tyre
from .soil import contact_length
from .tyre_model import table_stiffness


#: The RMS of n_nominal / n - 1 over the soil library's passable soils with an identifiable
#: sinkage, around ``paper_loose_sand`` at the FEDA tyre's 276 kPa and 16 929 N
#: (``core.estimator_config.library_spread``'s ``'pressure_law'``; tested): how far a soil's
#: 1/n may lie from the nominal's, relative.
LAW_SPREAD = 0.69


@dataclass(frozen=True)
class SoilFitConfig:
    """Settings of :class:`SoilFit` (SI; pressure spans in kPa).

    ``sinkage_sigma_m``: default standard deviation of one sinkage sample [assumption:
    0.7 mm, the difference of two 0.5 mm position sensors, the simulator's defaults];
    ``forgetting``: weight factor per sample (1: none).
    """

    sinkage_sigma_m: float = 7e-4
    min_pressure_span_kpa: float = 30.0
    max_n_rel_sigma: float = 0.1
    forgetting: float = 1.0
    min_sinkage_m: float = 1e-4

    def __post_init__(self):
        name = 'SoilFitConfig'
        check(name, 'sinkage_sigma_m', self.sinkage_sigma_m, 0.0, 1.0, low_open=True)
        check(name, 'min_pressure_span_kpa', self.min_pressure_span_kpa, 0.0, 1000.0)
        check(name, 'max_n_rel_sigma', self.max_n_rel_sigma, 0.0, 10.0, low_open=True)
        check(name, 'forgetting', self.forgetting, 0.0, 1.0, low_open=True)
        check(name, 'min_sinkage_m', self.min_sinkage_m, 0.0, 1.0, low_open=True)


@dataclass(frozen=True)
class SoilEstimate:
    """Bekker parameters fitted by :class:`SoilFit` (k in N/m^(n+2))."""

    k: float
    k_sigma: float
    n: float
    n_sigma: float                  # the prior's (LAW_SPREAD) while n is nominal
    n_identified: bool
    n_source: str                   # 'fit', 'shrunk' or 'nominal' (module docstring)
    samples: int
    pressure_span_kpa: float
    alpha: float
    beta: float
    covariance: tuple               # ((var a, cov), (cov, var b)) of the posterior
    chi2_reduced: float

    def predict_log_sinkage(self, ground_pressure_pa):
        """(ln z, its standard deviation) at a ground pressure (scalar or array, Pa)."""
        x = np.log(np.asarray(ground_pressure_pa, dtype=float))
        (vaa, vab), (_, vbb) = self.covariance
        return self.alpha + self.beta * x, np.sqrt(vaa + 2.0 * vab * x + vbb * x * x)

    def soil(self, template: Soil):
        """A Soil with these k and n (kc = 0, kphi = k) and the template's strength."""
        return replace(template, name=template.name + '_fit', n=self.n, kc=0.0, kphi=self.k,
                       source='fitted by core.soil_fit from (pressure, sinkage) samples',
                       description=f'{template.description} (fitted k, n)')

    def as_dict(self):
        """Plain dict (nan -> None)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out['covariance'] = [list(r) for r in self.covariance]
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in out.items()}


def ground_pressure_pa(tyre: Tyre, pressure_kpa, load_n):
    """Mean ground pressure F / A of the tyre's patch at a pressure and load (Pa).

    The chain of ``core.soil.identify``: delta = F / Kt(p), l = 2 sqrt(2 R0 delta - delta^2),
    A = b l (Kt from the tyre's table, vectorised like ``core.mobility``)."""
    p = np.asarray(pressure_kpa, dtype=float)
    kt = table_stiffness(tyre, p).reshape(p.shape)
    area = tyre.width_m * contact_length(tyre.radius_m, load_n / kt)
    return load_n / area


@dataclass
class SoilFit:
    """Recursive weighted least squares of (1) on samples of (pressure, load, sinkage)."""

    nominal: Soil
    tyre: Tyre = FEDA
    config: SoilFitConfig = field(default_factory=SoilFitConfig)

    def __post_init__(self):
        self.reset()

    def reset(self):
        """Forget every sample."""
        self._s = np.zeros(6)       # sums of w * [1, x, x^2, y, x y, y^2]
        self._count = 0
        self._p_min = math.inf
        self._p_max = -math.inf

    def add(self, pressure_kpa, load_n, sinkage_m, sigma_m=None):
        """One sample: tyre pressure (kPa) and load (N) as measured, sinkage (m)."""
        p = check('SoilFit', 'pressure_kpa', pressure_kpa, 0.0, None, low_open=True)
        f = check('SoilFit', 'load_n', load_n, 0.0, None, low_open=True)
        q = float(ground_pressure_pa(self.tyre, p, f))
        self.add_ground_pressure(q, sinkage_m, sigma_m, pressure_kpa=p)

    def add_ground_pressure(self, ground_pressure_pa, sinkage_m, sigma_m=None,
                            pressure_kpa=None):
        """One sample of (mean ground pressure Pa, sinkage m); ``pressure_kpa`` (optional)
        counts towards the pressure span that decides whether n is identified."""
        q = check('SoilFit', 'ground_pressure_pa', ground_pressure_pa, 0.0, None,
                  low_open=True)
        z = check('SoilFit', 'sinkage_m', sinkage_m, None, None)
        sigma = self.config.sinkage_sigma_m if sigma_m is None else check(
            'SoilFit', 'sigma_m', sigma_m, 0.0, None, low_open=True)
        z = max(z, self.config.min_sinkage_m)
        x, y = math.log(q), math.log(z)
        w = (z / sigma) ** 2
        self._s *= self.config.forgetting
        self._s += w * np.array([1.0, x, x * x, y, x * y, y * y])
        self._count += 1
        if pressure_kpa is not None:
            self._p_min = min(self._p_min, pressure_kpa)
            self._p_max = max(self._p_max, pressure_kpa)

    @property
    def samples(self):
        """Number of samples added."""
        return self._count

    @property
    def pressure_span_kpa(self):
        """Range of the pressures seen (0 before two samples)."""
        return max(self._p_max - self._p_min, 0.0)

    def _chi2(self, alpha, beta):
        """Weighted sum of squared residuals of (1) for (alpha, beta)."""
        sw, sx, sxx, sy, sxy, syy = self._s
        return max(syy - 2 * alpha * sy - 2 * beta * sxy + alpha * alpha * sw
                   + 2 * alpha * beta * sx + beta * beta * sxx, 0.0)

    def _posterior(self, beta0, beta_sigma):
        """(alpha, beta, covariance, reduced chi-square) of (1) with the prior
        N(beta0, beta_sigma^2) on beta; the data's information divided by the Birge ratio
        when above 1 (module docstring)."""
        sw, sx, sxx, sy, sxy, _ = self._s
        data = np.array([[sw, sx], [sx, sxx]])
        rhs = np.array([sy, sxy])
        prior = 1.0 / beta_sigma ** 2
        scale = 1.0
        for _ in range(2):                    # once, then again with the Birge ratio
            cov = np.linalg.inv(data / scale + np.array([[0.0, 0.0], [0.0, prior]]))
            alpha, beta = cov @ (rhs / scale + np.array([0.0, prior * beta0]))
            red = self._chi2(alpha, beta) / max(self._count - 2, 1)
            if red <= scale:
                break
            scale = red
        return float(alpha), float(beta), cov, red

    def estimate(self):
        """The current :class:`SoilEstimate` (ParameterError before the first sample)."""
        if self._count == 0:
            raise ParameterError('SoilFit.estimate: no samples yet')
        sw, sx, sxx = self._s[:3]
        span = self.pressure_span_kpa
        cfg = self.config
        beta0 = 1.0 / self.nominal.n
        beta_sigma = LAW_SPREAD * beta0            # the prior of beta (module docstring)
        source = 'nominal'
        det = sw * sxx - sx * sx
        if self._count >= 3 and span >= cfg.min_pressure_span_kpa and det > 1e-12 * sw * sxx:
            alpha, beta, cov, red = self._posterior(beta0, beta_sigma)
            if beta > 0.0 and 1.0 / beta <= 3.0:
                n_sigma = math.sqrt(cov[1, 1]) / beta ** 2
                source = 'fit' if n_sigma <= cfg.max_n_rel_sigma / beta else 'shrunk'
            # alpha's sigma given beta (the Gaussian's conditional variance)
            alpha_sigma_given_n = math.sqrt(max(cov[0, 0] - cov[0, 1] ** 2 / cov[1, 1], 0.0))
        if source == 'nominal':
            beta = beta0
            alpha = (self._s[3] - beta * sx) / sw
            red = self._chi2(alpha, beta) / max(self._count - 1, 1)
            mean_var = max(1.0, red) / sw             # of the samples' weighted mean ln z
            x_mean = sx / sw
            var_b = beta_sigma ** 2
            cov = np.array([[mean_var + x_mean ** 2 * var_b, -x_mean * var_b],
                            [-x_mean * var_b, var_b]])
            n_sigma = beta_sigma / beta ** 2
            alpha_sigma_given_n = math.sqrt(mean_var)
        identified = source == 'fit'
        if identified:
            grad = np.array([-1.0 / beta, alpha / beta ** 2])
            ln_k_sigma = math.sqrt(max(float(grad @ cov @ grad), 0.0))
        else:
            ln_k_sigma = alpha_sigma_given_n / beta
        k = math.exp(-alpha / beta)
        return SoilEstimate(
            k=k, k_sigma=k * ln_k_sigma, n=1.0 / beta, n_sigma=float(n_sigma),
            n_identified=identified, n_source=source, samples=self._count,
            pressure_span_kpa=span, alpha=float(alpha), beta=float(beta),
            covariance=tuple(tuple(float(v) for v in r) for r in cov),
            chi2_reduced=float(red))

    def deviation(self, pressure_kpa, load_n, sinkage_m, sigma_m=None):
        """|ln z - its prediction| of a sample, in standard deviations: the prediction's
        (the fit's covariance, which holds the prior's sigma of beta while n is not
        identified) and the sample's (``sigma_m`` / z, scaled by the fit's reduced
        chi-square when above 1) (ParameterError before the first sample)."""
        est = self.estimate()
        q = float(ground_pressure_pa(self.tyre, pressure_kpa, load_n))
        ln_z, sd = est.predict_log_sinkage(q)
        z = max(float(sinkage_m), self.config.min_sinkage_m)
        sigma = self.config.sinkage_sigma_m if sigma_m is None else sigma_m
        var = float(sd) ** 2 + max(1.0, est.chi2_reduced) * (sigma / z) ** 2
        return abs(math.log(z) - float(ln_z)) / math.sqrt(var)

    def predict_sinkage_m(self, pressure_kpa, load_n):
        """Predicted steady sinkage (m) at pressures (kPa, scalar or array) under a load."""
        est = self.estimate()
        ln_z, _ = est.predict_log_sinkage(ground_pressure_pa(self.tyre, pressure_kpa, load_n))
        return np.exp(ln_z)
