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
(``SoilFit.deviation``) is a soil the fit does not describe: the fit restarts (counted in
``soil_changes`` and ``resets``). This is how a change the filter follows by its stiffness
walk alone (no model change) still renews k and n. Only a fit of ``min_samples`` samples
judges.

**Settling after a restart.** A new soil under a loaded wheel rings: the wheel and the soil
masses swing about the new equilibrium. The rate rule cannot see it, because it is checked
only when a sample falls due, and the first stamp with a small rate is a turning point of the
swing, its farthest sinkage. Measured offline on the demo's drive (the terrain change from
loose sand to ``paper_dense_sand`` at 52 s, ``test/loop/test_planner_drive.py``): the
sinkage rings at about 8.7 Hz, 4 mm at first, decaying with a time constant of about 0.27 s;
the samples taken were its peaks and troughs (9.7 mm and 5.3-6.3 mm around a steady 5.9 mm),
and they moved the fitted n from 0.80 to 0.94. So a restarted fit takes no sample for
``settle_s`` from its first stamp that passes the rules above (1 s [assumption: the ringing
measured there is down to about 0.1 mm, under 2 % of the sinkage, by then]; skipped as
``settling``), and the run that restarts the fit is dropped with it (it was taken in the
same transient).

n is the nominal profile's until the pressures sampled span
``SoilFitConfig.min_pressure_span_kpa`` (30 kPa), then the fit's posterior with the
library's spread as its prior (``core.soil_fit``), flagged identified once certain enough;
k is valid once ``min_samples`` samples are in.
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
    settle_s: float = 1.0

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
        check('SteadyRule', 'settle_s', self.settle_s, 0.0, 3600.0)


@dataclass(frozen=True)
class BekkerEstimate:
    """What the estimator publishes: k (N/m^(n+2)) and n with their std and flags; stamp of
    the latest sample. ``n_sigma`` is the fit's (the prior's, the library's spread, while n
    is the nominal profile's); ``k_sigma`` is given n until n is identified."""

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
        self._settling = False      # the first fit (no restart) does not settle

    def _clear(self):
        self.fit.reset()
        self._last_ns = None
        self._new = None
        self._run = []              # consecutive samples the fit does not explain
        self._settling = True       # the settling starts at the next candidate
        self._settle_until = None   # no samples before (ns)

    def reset(self):
        """Forget every sample (a new soil: a model change, a reset) and settle; counted."""
        self._clear()
        self.resets += 1

    def due(self, t_ns):
        """True when a sample at t would respect ``period_s`` (check before computing one)."""
        if self._settle_until is not None and t_ns < self._settle_until:
            return False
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
        if self._settling:
            self._settling = False
            self._settle_until = t_ns + int(rule.settle_s * 1e9)
        if self._settle_until is not None and t_ns < self._settle_until:
            return 'settling'
        sample = (pressure_kpa, load_n, sinkage_m)
        self._last_ns = t_ns
        if self.fit.samples >= rule.min_samples and \
                self.fit.deviation(*sample) > rule.change_sigmas:
            self._run.append(sample)
            if len(self._run) < rule.change_samples:
                return 'unexplained'
            self.reset()
            self.soil_changes += 1
            self._settling = False
            self._settle_until = t_ns + int(rule.settle_s * 1e9)
            return 'restarted'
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
            n=e.n, n_sigma=e.n_sigma,
            n_identified=e.n_identified, samples=e.samples,
            pressure_span_kpa=e.pressure_span_kpa)
