"""The estimator's health: outlier gating, NIS consistency and the state checks.

:class:`Consistency` decides what a gated update means (an outlier or a model change), keeps
the covariance matching (``q_scale`` from an average of NIS/dof) and the windowed NIS test
(``nis_state``, divergence). :func:`state_problem` and :func:`clamp_parameters` check the
filter state after a prediction. :func:`chi2_bounds` and :func:`nees` are the consistency
figures of the benchmark. None of these touch the filter: the filter acts on their verdicts.
"""

import math
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dpotrf
from scipy.stats import chi2

from .estimator_model import NX, POSITION_LIMIT_M, SENSORS, VELOCITY_LIMIT_MPS


class Consistency:
    """Gating decisions and NIS consistency of one filter (see :class:`~.Gating`).

    ``q_scale`` is the covariance-matching factor on the wheel and soil acceleration noise,
    ``nis_state`` the verdict of the last NIS window (``'ok'``, ``'low'``: over-conservative,
    ``'high'``), ``last_nis_window_mean`` that window's mean NIS (normalised to 2 dof).
    """

    def __init__(self):
        self._gated_step = {}
        self._bounds = (None, None)     # (gating, its nis_bounds(2))
        self.last_nis_window_mean = math.nan
        self.reset()

    def reset(self):
        """Forget the rejections in a row, the NIS averages and the window (re-initialisation)."""
        self._rejections_in_row = dict.fromkeys(SENSORS, 0)
        self._window = []
        self._windows_high = 0
        self.nis_state = 'ok'
        self.nis_ema = 1.0
        self.q_scale = 1.0

    def snapshot(self):
        """Everything :meth:`restore` needs to go back to this moment (for a re-run of the
        filter from a late measurement's time)."""
        # The window by reference and length: it is only appended to, and replaced (never
        # cleared in place) when it ends, so its first n values stay what they were.
        return (dict(self._gated_step), dict(self._rejections_in_row),
                (self._window, len(self._window)), self._windows_high, self.nis_state,
                self.nis_ema, self.q_scale, self.last_nis_window_mean)

    def restore(self, snap):
        """Go back to a :meth:`snapshot`."""
        (gated, in_row, window, self._windows_high, self.nis_state, self.nis_ema,
         self.q_scale, self.last_nis_window_mean) = snap
        self._gated_step, self._rejections_in_row = dict(gated), dict(in_row)
        self._window = window[0][:window[1]]

    def reopen(self):
        """Start the NIS window and the divergence count again (covariance re-opened)."""
        self._window = []
        self._windows_high = 0

    def clear_window(self):
        """Start the NIS window again (gating changed)."""
        self._window = []

    def gate(self, sensor, nis, dim, step, gating):
        """A gated update of ``sensor`` (NIS above the gate) at prediction ``step``.

        Returns (verdict, diverged): verdict ``'gated'`` (an outlier: reject it) or
        ``'model_change'`` (re-open the covariance and take the measurement); ``diverged``
        if this NIS completed the divergence windows (re-initialise first).
        """
        self._rejections_in_row[sensor] += 1
        # A second gated update while the recent innovations were already far too large
        # (covariance matching at its strongest) is a model change, not another outlier.
        alarmed = self._rejections_in_row[sensor] >= 2 and \
            self.q_scale >= gating.model_change_q_scale
        diverged = self.record(nis, dim, gating)
        # Both sensors gated at the same time is not an outlier of one sensor (their
        # noises are independent) but the model failing: treat it as a model change.
        both = any(self._gated_step.get(other) == step for other in SENSORS if other != sensor)
        self._gated_step[sensor] = step
        # A divergence re-initialises the filter, which forgets the rejections in a row.
        in_row = 0 if diverged else self._rejections_in_row[sensor]
        if not (both or alarmed) and in_row < gating.max_consecutive_rejections:
            return 'gated', diverged
        return 'model_change', diverged

    def accept(self, sensor):
        """An update of ``sensor`` is taken: its run of rejections ends."""
        self._rejections_in_row[sensor] = 0

    def record(self, nis, dim, gating):
        """Add one NIS of a ``dim``-dimensional update; return True on NIS divergence
        (``divergence_windows`` windows in a row above the upper bound)."""
        g = gating
        a = 1.0 / g.adaptive_updates
        self.nis_ema += a * (min(nis / dim, 1e4) - self.nis_ema)
        r = self.nis_ema
        if r > g.adaptive_onset:
            self.q_scale = min((r / g.adaptive_onset) ** g.adaptive_power, g.adaptive_max)
        elif r < 1.0:
            self.q_scale = max(r ** g.adaptive_power, g.adaptive_floor)
        else:
            self.q_scale = 1.0
        values = self._window
        # Normalise to 2 dof so 1-D and 2-D updates share one window (mean dof 2).
        values.append(min(nis, 1e6) * 2.0 / dim)
        if len(values) < g.nis_window:
            return False
        mean = sum(values) / len(values)
        self._window = []               # a new list: snapshots keep the old one
        if self._bounds[0] is not g:
            self._bounds = (g, g.nis_bounds(2))     # chi-square quantiles: once per gating
        low, high = self._bounds[1]
        diverged = False
        if mean > high:
            self._windows_high += 1
            self.nis_state = 'high'
            diverged = self._windows_high >= g.divergence_windows
        else:
            self._windows_high = 0
            self.nis_state = 'low' if mean < low else 'ok'
        self.last_nis_window_mean = mean
        return diverged


def state_problem(x, p):
    """Why the state x and its (symmetric) covariance p are unusable, or None.

    ``'non_finite_state'``, ``'state_out_of_range'`` (finite but physically absurd: metres of
    sinkage, a diverged filter) or ``'covariance_not_pd'`` (Cholesky fails).
    """
    # A sum is finite only if every term is (or, for terms beyond 1e300, when it overflows,
    # which is as absurd a covariance): one reduction instead of an array of flags.
    if not (math.isfinite(float(x.sum())) and math.isfinite(float(p.sum()))):
        return 'non_finite_state'
    m = x[:6].tolist()      # plain floats: six of them are cheaper than array reductions
    if max(map(abs, m[:3])) > 2.0 * POSITION_LIMIT_M[1] or \
            max(map(abs, m[3:])) > 2.0 * VELOCITY_LIMIT_MPS:
        return 'state_out_of_range'
    # LAPACK's Cholesky (dpotrf, lower, as numpy.linalg.cholesky) called directly: its info
    # is > 0 when p is not positive definite; the factor is not needed (numpy's wrapper
    # costs 6 times the factorisation of an 8 x 8 matrix).
    if dpotrf(p, lower=1)[1] != 0:
        return 'covariance_not_pd'
    return None


def clamp_parameters(x, config):
    """Clamp ln K and the log mass scale of x (in place) to the configured ranges; return
    the counter keys of the clamps made (``'stiffness_clamped'``, ``'mass_scale_clamped'``).

    ln K cannot make K negative; a K outside the plausible range is clamped - an
    unidentifiably stiff soil (sinkage below the sensor noise) drives it up without bound.
    """
    lo, hi, mu_max = _log_limits(config)
    theta, mu = x[6], x[7]
    if lo <= theta <= hi and abs(mu) <= mu_max:
        return ()                   # the common case: nothing to clamp
    clamped = []
    if not lo <= theta <= hi:
        x[6] = min(max(theta, lo), hi)
        clamped.append('stiffness_clamped')
    if abs(mu) > mu_max:
        x[7] = min(max(mu, -mu_max), mu_max)
        clamped.append('mass_scale_clamped')
    return clamped


def _log_limits(config):
    """(ln K_min, ln K_max, ln mass_scale_limit) of a config, computed once per limits."""
    return _logs(config.stiffness_min_n_per_m, config.stiffness_max_n_per_m,
                 config.mass_scale_limit)


@lru_cache(maxsize=64)
def _logs(*values):
    return tuple(math.log(v) for v in values)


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


def integrated_autocorrelation_time(series, c=5.0):
    """Integrated autocorrelation time of a series (in samples, at least 1): 1 + 2 sum of its
    autocorrelations up to the first lag M >= c tau (Sokal's automatic window, Sokal 1997,
    "Monte Carlo methods in statistical mechanics"; the estimator of emcee's
    ``integrated_time``)."""
    x = np.asarray(series, dtype=float)
    x = x - x.mean()
    n = x.size
    if n < 2 or not np.any(x):
        return 1.0
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf /= acf[0]
    taus = 2.0 * np.cumsum(acf) - 1.0
    window = np.nonzero(np.arange(n) >= c * taus)[0]
    m = window[0] if window.size else n - 1
    return float(max(taus[m], 1.0))


def time_averaged_nees(series, dof, probability=0.95):
    """Time-averaged NEES of one run and its two-sided chi-square interval.

    For K independent samples of a consistent filter, K times the average is chi-square with
    K dof degrees of freedom (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4). A filter's errors
    are correlated in time, so K is replaced by the effective number of independent samples
    K / tau (tau: :func:`integrated_autocorrelation_time` of the NEES series). Returns
    (average, low, high, K, K_eff).
    """
    v = np.asarray(series, dtype=float)
    k = v.size
    k_eff = max(k / integrated_autocorrelation_time(v), 1.0)
    a = (1.0 - probability) / 2.0
    return (float(v.mean()), float(chi2.ppf(a, dof * k_eff)) / k_eff,
            float(chi2.ppf(1.0 - a, dof * k_eff)) / k_eff, k, k_eff)
