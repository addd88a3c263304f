"""Vectorised parametric sweep: N wheel-soil configurations stepped at once (ROS-free).

A configuration is a soil, a tyre pressure and a wheel load (soil x pressure x load grid).
For each one, :func:`~tyre_soil_ros.core.soil.identify` gives the model elements,
:func:`~tyre_soil_ros.core.model.state_matrices` the continuous (A, B), and the exact
zero-order-hold discretisation is done for all configurations together with
``scipy.linalg.expm`` on the stacked augmented matrices

    expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]

(Van Loan 1978; the same construction as ``scipy.signal.cont2discrete(method='zoh')``, which
``model.discretise`` uses for one configuration). The result is cached per grid and dt.

Stepping: x_{k+1} = Ad x_k + Bd u_k for all N configurations in one batched matrix-vector
product. The layout is "configuration last": Ad is stored as (6, 6, N) and the states as
(6, N), so ``np.einsum('ijn,jn->in', Ad, x)`` runs 36 contiguous multiply-adds of length N,
which on this project's machines is 2-3x faster than the (N, 6, 6) @ (N, 6) stack of small
matrix products (measured by ``bench/bench_model.py``).
"""

from collections import OrderedDict
from dataclasses import dataclass
import itertools

import numpy as np
from scipy.linalg import expm

from .errors import ParameterError
from .model import state_matrices
from .params import check, ModelElements, Tyre
from .soil import identify, IdentificationOptions

#: Element names in the order of the columns of :attr:`Sweep.elements`.
ELEMENT_NAMES = tuple(ModelElements.__dataclass_fields__)

#: Discretisations kept by :func:`discretise_batch` (grid bytes + dt -> matrices).
_CACHE_SIZE = 8
_CACHE = OrderedDict()


def discretise_batch(a, b, dt, chunk=2048):
    """Exact ZOH of stacked systems: a (N, n, n), b (N, n, m) -> (ad, bd) of the same shapes.

    One ``scipy.linalg.expm`` call per chunk of ``chunk`` configurations on the stacked
    augmented matrices [[A, B], [0, 0]] dt. Results are cached on the bytes of (a, b, dt).
    """
    dt = check('discretise_batch', 'dt', dt, 0.0, 10.0, low_open=True)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2]:
        raise ValueError(f'discretise_batch: a has shape {a.shape}; expected (N, n, n)')
    if b.ndim != 3 or b.shape[:2] != a.shape[:2]:
        raise ValueError(f'discretise_batch: b has shape {b.shape}; expected '
                         f'({a.shape[0]}, {a.shape[1]}, m)')
    key = (a.tobytes(), b.tobytes(), dt)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    count, n, m = b.shape
    ad = np.empty_like(a)
    bd = np.empty_like(b)
    for lo in range(0, count, chunk):
        hi = min(lo + chunk, count)
        aug = np.zeros((hi - lo, n + m, n + m))
        aug[:, :n, :n] = a[lo:hi] * dt
        aug[:, :n, n:] = b[lo:hi] * dt
        phi = expm(aug)
        ad[lo:hi] = phi[:, :n, :n]
        bd[lo:hi] = phi[:, :n, n:]
    _CACHE[key] = (ad, bd)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return ad, bd


@dataclass(frozen=True)
class Configuration:
    """One point of the grid: soil profile name, tyre pressure (kPa) and wheel load (N)."""

    soil: str
    pressure_kpa: float
    load_n: float


@dataclass
class SweepResult:
    """Per-configuration figures of :meth:`Sweep.run` (arrays of length N, SI units)."""

    peak_sinkage_m: np.ndarray
    final_sinkage_m: np.ndarray
    static_sinkage_m: np.ndarray
    steps: int
    dt: float


class Sweep:
    """N configurations of the linear three-mass model stepped together with a fixed dt.

    ``soils`` maps profile names to :class:`~tyre_soil_ros.core.params.Soil`; the grid is
    every (soil, pressure, load) combination, in that nesting order. Combinations that
    :func:`identify` rejects (tyre deflection reaching the radius) are left out and listed
    in :attr:`rejected` with the reason. The state starts at rest, unloaded (x = 0), and the
    input of each configuration is its own load F and an actuator force fa (default 0).
    """

    def __init__(self, soils, pressures_kpa, loads_n, dt=1e-3, tyre=None,
                 options=IdentificationOptions()):
        self.dt = check('Sweep', 'dt', dt, 0.0, 10.0, low_open=True)
        self.tyre = tyre or Tyre()
        configs, rows, mats, rejected = [], [], [], []
        for (name, soil), p, w in itertools.product(
                dict(soils).items(), np.atleast_1d(pressures_kpa), np.atleast_1d(loads_n)):
            try:
                e = identify(soil, self.tyre, float(p), float(w), options).elements
            except ParameterError as exc:
                rejected.append((Configuration(name, float(p), float(w)), str(exc)))
                continue
            configs.append(Configuration(name, float(p), float(w)))
            rows.append([getattr(e, k) for k in ELEMENT_NAMES])
            mats.append(state_matrices(e))
        if not configs:
            raise ParameterError('Sweep: no valid configuration in the grid')
        self.configs = configs
        self.rejected = rejected
        #: (N, 9) model elements, columns :data:`ELEMENT_NAMES`.
        self.elements = np.array(rows)
        a = np.stack([m[0] for m in mats])
        b = np.stack([m[1] for m in mats])
        ad, bd = discretise_batch(a, b, self.dt)
        #: Discrete matrices in the "configuration last" layout: (6, 6, N) and (6, 2, N).
        self.ad = np.ascontiguousarray(ad.transpose(1, 2, 0))
        self.bd = np.ascontiguousarray(bd.transpose(1, 2, 0))
        self.load_n = np.array([c.load_n for c in configs])
        self.x = np.zeros((6, len(configs)))
        self._next = np.empty_like(self.x)
        self._drive = None

    def __len__(self):
        return len(self.configs)

    def element(self, name):
        """Column of one model element over the configurations (e.g. ``'ks'``)."""
        return self.elements[:, ELEMENT_NAMES.index(name)]

    def static_sinkage(self, load_n=None):
        """Linear static sinkage Zs = F (1/Ks + 1/Kss) of every configuration (m)."""
        load = self.load_n if load_n is None else load_n
        return load * (1.0 / self.element('ks') + 1.0 / self.element('kss'))

    def equilibrium(self, load_n=None, force_n=0.0):
        """Fixed point x* = (I - Ad)^-1 Bd u of the discrete map for every configuration.

        Returns (6, N). For the exact ZOH map it equals the continuous statics
        (``model.static_state``): Zs = F (1/Ks + 1/Kss).
        """
        lhs = np.eye(6)[None] - self.ad.transpose(2, 0, 1)
        rhs = self.drive(load_n, force_n).T[..., None]
        return np.linalg.solve(lhs, rhs)[..., 0].T

    def reset(self, x0=None):
        """Set every state to ``x0`` (6,) or (6, N); default: at rest, unloaded."""
        self.x[...] = 0.0 if x0 is None else np.asarray(x0, dtype=float).reshape(6, -1)

    def drive(self, load_n=None, force_n=0.0):
        """The constant input term Bd u as (6, N), for loads/forces scalar or per config."""
        load = self.load_n if load_n is None else np.broadcast_to(load_n, self.load_n.shape)
        return self.bd[:, 0, :] * load + self.bd[:, 1, :] * force_n

    def step(self, load_n=None, force_n=0.0, drive=None):
        """x <- Ad x + Bd [F, fa] for all configurations; return the states (6, N).

        ``drive`` (from :meth:`drive`) skips recomputing the input term for constant inputs.
        """
        if drive is None:
            drive = self.drive(load_n, force_n)
        np.einsum('ijn,jn->in', self.ad, self.x, out=self._next)
        self._next += drive
        self.x, self._next = self._next, self.x
        return self.x

    def run(self, steps, load_n=None, force_n=0.0):
        """Step ``steps`` times under constant inputs from the current state.

        Returns a :class:`SweepResult` with the peak and final sinkage of each configuration.
        """
        steps = int(steps)
        if steps < 1:
            raise ValueError(f'Sweep.run: steps = {steps}; expected at least 1')
        drive = self.drive(load_n, force_n)
        peak = self.x[1].copy()
        for _ in range(steps):
            x = self.step(drive=drive)
            np.maximum(peak, x[1], out=peak)
        return SweepResult(peak_sinkage_m=peak, final_sinkage_m=self.x[1].copy(),
                           static_sinkage_m=self.static_sinkage(load_n), steps=steps,
                           dt=self.dt)

    def trajectory(self, steps, load_n=None, force_n=0.0):
        """States after each of ``steps`` steps under constant inputs: (steps + 1, N, 6)."""
        drive = self.drive(load_n, force_n)
        out = np.empty((int(steps) + 1, len(self), 6))
        out[0] = self.x.T
        for k in range(int(steps)):
            out[k + 1] = self.step(drive=drive).T
        return out
