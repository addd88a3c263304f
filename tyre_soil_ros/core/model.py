"""The linear models of Emam et al. (2011) in state-space form (doc/model.md §2).

Conventions: displacements positive downward from the unloaded position, SI units. Sinkage is
Zs, tyre deflection is Zw - Zs. The three-mass state is x = [Zw, Zs, Zss, Zw', Zs', Zss'] and
the inputs are u = [F, fa]: F the vertical wheel load on the wheel mass, fa the actuator force
between wheel and soil mass (fa > 0 pushes the wheel up and the soil down).

    Mw Zw''  = F - fa - Kt (Zw - Zs) - Ct (Zw' - Zs')
    Ms Zs''  = fa + Kt (Zw - Zs) + Ct (Zw' - Zs') - Ks (Zs - Zss) - Cs (Zs' - Zss')
    Mss Zss'' = Ks (Zs - Zss) + Cs (Zs' - Zss') - Kss Zss - Css Zss'

The two-layer soil model (paper eqs 4-7) is the same with the load F on the soil mass and no
wheel: state [Zs, Zss, Zs', Zss'], input [F].

Css is the sub-soil dashpot in parallel with Kss (0 in the paper's model). The *airborne*
model (``contact=False``) drops the contact: the tyre element (Kt, Ct) and the actuator force,
which acts through the tyre (the paper's fa stands for the force of a change of inflation
pressure); the wheel and the soil move separately (the plants switch to it while the contact
would pull the soil, see plant.py).
"""

from dataclasses import dataclass

import numpy as np

from .params import check, ModelElements

#: Names of the three-mass state components, in order.
STATE_NAMES = ('wheel_m', 'soil_m', 'subsoil_m', 'wheel_mps', 'soil_mps', 'subsoil_mps')


def mass_matrix(e: ModelElements):
    """M = diag(Mw, Ms, Mss) in kg."""
    return np.diag([e.mw, e.ms, e.mss])


def stiffness_matrix(e: ModelElements, contact=True):
    """K = [[Kt, -Kt, 0], [-Kt, Kt+Ks, -Ks], [0, -Ks, Ks+Kss]] in N/m (Kt = 0 airborne)."""
    kt = e.kt if contact else 0.0
    return np.array([[kt, -kt, 0.0],
                     [-kt, kt + e.ks, -e.ks],
                     [0.0, -e.ks, e.ks + e.kss]])


def damping_matrix(e: ModelElements, contact=True):
    """C = [[Ct, -Ct, 0], [-Ct, Ct+Cs, -Cs], [0, -Cs, Cs+Css]] in N s/m (Ct = 0 airborne)."""
    ct = e.ct if contact else 0.0
    return np.array([[ct, -ct, 0.0],
                     [-ct, ct + e.cs, -e.cs],
                     [0.0, -e.cs, e.cs + e.css]])


#: Input distribution of [F, fa] onto the three masses (force balance, before M^-1).
INPUT_FORCES = np.array([[1.0, -1.0],
                         [0.0, 1.0],
                         [0.0, 0.0]])


def state_matrices(e: ModelElements, contact=True):
    """Continuous-time (A, B) of the active three-mass model; B's columns are [F, fa].

    A = [[0, I], [-M^-1 K, -M^-1 C]], B = [[0], [M^-1 G]] with G the input forces. The
    passive model is the first column of B alone. ``contact=False``: the airborne model
    (no tyre element, and the fa column of B is zero).
    """
    minv = np.array([1.0 / e.mw, 1.0 / e.ms, 1.0 / e.mss])
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    a[3:, :3] = -minv[:, None] * stiffness_matrix(e, contact)
    a[3:, 3:] = -minv[:, None] * damping_matrix(e, contact)
    b = np.zeros((6, 2))
    b[3:, :] = minv[:, None] * INPUT_FORCES
    if not contact:
        b[:, 1] = 0.0
    return a, b


def tyre_force(e: ModelElements, x, force_n=0.0):
    """Contact force on the soil Kt (Zw - Zs) + Ct (Zw' - Zs') + fa in N (> 0: pushing).

    ``force_n`` = 0 gives the tyre element's own force.
    """
    return e.kt * (x[0] - x[1]) + e.ct * (x[3] - x[4]) + force_n


def soil_state_matrices(e: ModelElements):
    """Continuous-time (A, B) of the two-layer soil model (paper eqs 4-6), input [F]."""
    a = np.array([
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-e.ks / e.ms, e.ks / e.ms, -e.cs / e.ms, e.cs / e.ms],
        [e.ks / e.mss, -(e.ks + e.kss) / e.mss, e.cs / e.mss, -(e.cs + e.css) / e.mss],
    ])
    b = np.array([[0.0], [0.0], [1.0 / e.ms], [0.0]])
    return a, b


def discretise(a, b, dt):
    """Exact zero-order-hold discretisation (scipy.signal.cont2discrete, method 'zoh')."""
    # Imported here: scipy.signal costs ~0.6 s of CPU to import, and the nodes (which step
    # with zoh()) never need it; a restarted node is back sooner.
    from scipy.signal import cont2discrete
    dt = check('discretise', 'dt', dt, 0.0, 10.0, low_open=True)
    n = a.shape[0]
    ad, bd, _, _, _ = cont2discrete((a, b, np.eye(n), np.zeros((n, b.shape[1]))), dt,
                                    method='zoh')
    return ad, bd


def zoh(a, b, dt):
    """Exact ZOH discretisation by one matrix exponential of [[A, B], [0, 0]] dt.

    The same result as :func:`discretise` (scipy.signal.cont2discrete), without its
    bookkeeping: the plants call it in their stepping loop.
    """
    # Imported here: the controller imports this module (through core.plant) but never
    # discretises; scipy.linalg is ~0.15 s of its start-up CPU (bench/bench_startup.py).
    from scipy.linalg import expm
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    phi = expm(aug)
    return phi[:n, :n], phi[:n, n:]


def static_state(e: ModelElements, load_n, force_n=0.0):
    """Static equilibrium x under constant F and fa (doc/model.md §6, check 1).

    Zss = F/Kss, Zs = F (1/Ks + 1/Kss), Zw = Zs + (F - fa)/Kt; velocities zero.
    """
    zss = load_n / e.kss
    zs = zss + load_n / e.ks
    zw = zs + (load_n - force_n) / e.kt
    return np.array([zw, zs, zss, 0.0, 0.0, 0.0])


def soil_static_state(e: ModelElements, load_n):
    """Static equilibrium [Zs, Zss, 0, 0] of the two-layer soil model."""
    zss = load_n / e.kss
    return np.array([zss + load_n / e.ks, zss, 0.0, 0.0])


@dataclass(frozen=True)
class Modes:
    """Natural frequencies and damping of the three-mass model."""

    undamped_hz: np.ndarray     # sqrt(eig(M^-1 K)) / 2 pi, ascending
    damped_hz: np.ndarray       # |Im(lambda)| / 2 pi of the oscillatory poles, ascending
    damping_ratio: np.ndarray   # -Re(lambda)/|lambda| of those poles
    poles: np.ndarray           # all eigenvalues of A


def modes(e: ModelElements):
    """Undamped natural frequencies, damped frequencies and damping ratios."""
    m = mass_matrix(e)
    k = stiffness_matrix(e)
    w2 = np.linalg.eigvals(np.linalg.solve(m, k)).real
    undamped = np.sort(np.sqrt(np.maximum(w2, 0.0))) / (2.0 * np.pi)
    poles = np.linalg.eigvals(state_matrices(e)[0])
    upper = poles[poles.imag > 0.0]
    order = np.argsort(np.abs(upper.imag))
    upper = upper[order]
    return Modes(undamped_hz=undamped, damped_hz=np.abs(upper.imag) / (2.0 * np.pi),
                 damping_ratio=-upper.real / np.abs(upper), poles=poles)


def simulate_linear(e: ModelElements, time_s, load_n, force_n=None, x0=None):
    """Exact ZOH response of the active three-mass model to sampled inputs.

    ``time_s`` must be uniformly spaced; ``load_n``/``force_n`` are held constant over each
    step (zero-order hold). Returns the states, shape (len(time_s), 6).
    """
    time_s = np.asarray(time_s, dtype=float)
    dt = float(time_s[1] - time_s[0])
    if not np.allclose(np.diff(time_s), dt, rtol=1e-9, atol=1e-12):
        raise ValueError('simulate_linear: time_s must be uniformly spaced')
    u = np.zeros((time_s.size, 2))
    u[:, 0] = load_n
    if force_n is not None:
        u[:, 1] = force_n
    ad, bd = discretise(*state_matrices(e), dt)
    x = np.zeros((time_s.size, 6))
    x[0] = 0.0 if x0 is None else x0
    for i in range(time_s.size - 1):
        x[i + 1] = ad @ x[i] + bd @ u[i]
    return x
