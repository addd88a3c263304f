"""Bekker k and n online: the estimator's steady sinkage at the measured pressure and load,
fitted by :class:`~tyre_soil_ros.core.soil_fit.SoilFit` (issue 17's estimate).

What the fit needs is the *static* pressure-sinkage law q = k z^n (doc/model.md §4): a sample
must be a sinkage in equilibrium with the load at the tyre's pressure. A stamp's estimate is
taken as a sample ("steady") when all of these hold (:class:`SteadyRule`):

* the estimate is valid and the tyre carries load (the wheel is not airborne; see
  ``EstimatorFrontEnd``): an unloaded tyre says nothing about the soil's law;
* the soil is not moving: the filter's sinkage velocity |Zs'| is at most
  ``max_sinkage_rate_mps`` (default 5 mm/s [assumption]: a CTIS ramp of 10 kPa/s moves the
  steady sinkage of the softest soil of the library the estimator passes by about 1 mm/s,
  quasi-static, while the transient after a load step or a terrain change runs at tens of
  mm/s);
* the measured load has not changed by more than ``max_load_change`` (2 % [assumption]; the
  load sensor's noise is 0.3 % of the nominal load) over the last ``load_window_s`` (0.2 s,
  about ten periods of the soil's slowest mode in the library);
* the sinkage is at least ``min_sinkage_m`` (1 mm, two sensor noises): a firm soil's sinkage
  below the noise carries no information on k or n;
* at most one sample per ``period_s`` (0.05 s): consecutive estimates are strongly
  correlated, and the fit's sample sigma is the sensors' (0.7 mm), not the filter's.

A new soil under the wheel restarts the fit: besides the estimator's own model changes and
resets, a run of ``change_samples`` consecutive steady samples (5 [assumption]: a quarter
of a second at the default period, longer than a single outlier, shorter than the settling
after a change) each more than ``change_sigmas`` (4 [assumption]: a false alarm of a
Gaussian sample about 6e-5, to the power of the run) from the fit's prediction
(``SoilFit.deviation``) is a soil the fit does not describe: the fit restarts from that run
(counted in ``soil_changes`` and ``resets``). This is how a change the filter follows by
its stiffness walk alone (no model change) still renews k and n. Only a fit of
``min_samples`` samples judges.

n is the nominal profile's, flagged, until the pressures sampled span
``SoilFitConfig.min_pressure_span_kpa`` (30 kPa) and the fitted n is certain enough; k is
valid once ``min_samples`` samples are in (with the nominal n until then).
"""

from dataclasses import dataclass
import math

from .params import check
from .soil_fit import SoilFit, SoilFitConfig


@dataclass(frozen=True)
class SteadyRule:
    """When an estimate is a steady-sinkage sample (see the module docstring)."""

    period_s: float = 0.05
    max_sinkage_rate_mps: float = 0.005
    load_window_s: float = 0.2
    max_load_change: float = 0.02
    min_sinkage_m: float = 1e-3
    min_samples: int = 20
    change_sigmas: float = 4.0
    change_samples: int = 5

    def __post_init__(self):
        check('SteadyRule', 'period_s', self.period_s, 0.0, 3600.0, low_open=True)
        check('SteadyRule', 'max_sinkage_rate_mps', self.max_sinkage_rate_mps, 0.0, 10.0,
              low_open=True)
        check('SteadyRule', 'load_window_s', self.load_window_s, 0.0, 60.0)
        check('SteadyRule', 'max_load_change', self.max_load_change, 0.0, 1.0, low_open=True)
        check('SteadyRule', 'min_sinkage_m', self.min_sinkage_m, 0.0, 1.0)
        check('SteadyRule', 'min_samples', self.min_samples, 1, 1e9)
        check('SteadyRule', 'change_sigmas', self.change_sigmas, 0.0, 1e6, low_open=True)
        check('SteadyRule', 'change_samples', self.change_samples, 1, 1e9)


@dataclass(frozen=True)
class BekkerEstimate:
    """What the estimator publishes: k (N/m^(n+2)) and n with their std and flags; stamp of
    the latest sample. ``n_sigma`` is 0 while n is the nominal profile's (not an estimate)."""

    stamp_ns: int
    k: float
    k_sigma: float
    k_valid: bool
    n: float
    n_sigma: float
    n_identified: bool
    samples: int
    pressure_span_kpa: float


class BekkerOnline:
    """Steady samples of the estimator's sinkage, fitted to Bekker's law."""

    def __init__(self, nominal, tyre, rule=None, fit_config=None):
        self.rule = rule or SteadyRule()
        self.fit = SoilFit(nominal=nominal, tyre=tyre, config=fit_config or SoilFitConfig())
        self.resets = 0
        self.soil_changes = 0
        self._clear()

    def _clear(self):
        self.fit.reset()
        self._last_ns = None
        self._new = None
        self._run = []              # consecutive samples the fit does not explain

    def reset(self):
        """Forget every sample (a new soil: a model change, a reset); counted."""
        self._clear()
        self.resets += 1

    def due(self, t_ns):
        """True when a sample at t would respect ``period_s`` (check before computing one)."""
        return self._last_ns is None or t_ns - self._last_ns >= self.rule.period_s * 1e9

    def offer(self, t_ns, sinkage_m, sinkage_rate_mps, pressure_kpa, load_n, load_before_n,
              usable=True):
        """A stamp's estimate: sinkage (m) and its rate (m/s), the low-passed measured tyre
        pressure (kPa), the load now and ``load_window_s`` earlier (N); ``usable``: valid and
        loaded. Returns why it was not taken (a word) or None when it was added."""
        rule = self.rule
        if not self.due(t_ns):
            return 'not_due'
        if not usable:
            return 'unusable'
        if abs(sinkage_rate_mps) > rule.max_sinkage_rate_mps:
            return 'moving'
        if not (load_n > 0.0 and abs(load_n - load_before_n)
                <= rule.max_load_change * load_n):
            return 'load_changing'
        if sinkage_m < rule.min_sinkage_m:
            return 'too_shallow'
        if not all(map(math.isfinite, (sinkage_m, pressure_kpa, load_n))):
            return 'unusable'
        sample = (pressure_kpa, load_n, sinkage_m)
        self._last_ns = t_ns
        if self.fit.samples >= rule.min_samples and \
                self.fit.deviation(*sample) > rule.change_sigmas:
            self._run.append(sample)
            if len(self._run) < rule.change_samples:
                return 'unexplained'
            run = self._run
            self.reset()
            self.soil_changes += 1
            self._last_ns = t_ns
            for earlier in run[:-1]:
                self.fit.add(*earlier)
        self._run = []
        self.fit.add(*sample)
        self._new = t_ns
        return None

    def take(self):
        """The :class:`BekkerEstimate` after a new sample (once), else None."""
        if self._new is None:
            return None
        t, self._new = self._new, None
        return self.estimate(t)

    def estimate(self, stamp_ns=0):
        """The current :class:`BekkerEstimate` (None before the first sample)."""
        if self.fit.samples == 0:
            return None
        e = self.fit.estimate()
        return BekkerEstimate(
            stamp_ns=stamp_ns, k=e.k, k_sigma=e.k_sigma if math.isfinite(e.k_sigma) else 0.0,
            k_valid=e.samples >= self.rule.min_samples and math.isfinite(e.k_sigma),
            n=e.n, n_sigma=e.n_sigma if e.n_identified else 0.0,
            n_identified=e.n_identified, samples=e.samples,
            pressure_span_kpa=e.pressure_span_kpa)
