"""ROS-free tests of the soil-stiffness EKF (tyre_soil_ros.core.estimator).

Data: the core plant (paper kind, 1 ms step) under the simulator's default load step
(0 -> 16 929 N at 0.5 s), sampled at 200 Hz with seeded Gaussian noise of the simulator's
defaults (0.5 mm on positions, 10 mm/s on velocities, 50 N on the load).
"""

import math

import numpy as np
import pytest

from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.estimator import (EstimatorConfig, Gating, Noise, SoilStiffnessEKF)
from tyre_soil_ros.core.model import discretise, state_matrices
from tyre_soil_ros.core.pid import SinkageController
from tyre_soil_ros.core.plant import Plant, PlantConfig
from tyre_soil_ros.core.tuning import controller_config, DEFAULT_GAINS

POS, VEL, LOAD = 0.5e-3, 0.01, 50.0
F_NOM = 16_929.0


def measurements(soil, duration_s, seed, rate_hz=200.0, change=None):
    """Yield (truth x, true K, wheel z, deflection z, measured load) at the sensor rate."""
    rng = np.random.default_rng(seed)
    plant = Plant(PlantConfig(soil=soil))
    every = int(round(1.0 / (rate_hz * 1e-3)))
    for i in range(int(round(duration_s / 1e-3))):
        t = i * 1e-3
        if change is not None and t >= change[0] and plant.config.soil is not change[1]:
            plant.set_config(plant.config.with_(soil=change[1]))
        x = plant.step(1e-3, F_NOM if t >= 0.5 else 0.0, 0.0)
        if (i + 1) % every:
            continue
        load = F_NOM if (i + 1) * 1e-3 >= 0.5 else 0.0
        yield (x.copy(), plant.soil_stiffness(),
               np.array([x[0] + rng.normal(0, POS), x[3] + rng.normal(0, VEL)]),
               np.array([x[0] - x[1] + rng.normal(0, POS), x[3] - x[4] + rng.normal(0, VEL)]),
               load + rng.normal(0, LOAD))


def run(est, data, dt=5e-3, on_step=None):
    """Feed the filter; return arrays of (truth Zs, estimated Zs, raw Zs, K ratio)."""
    out = []
    last_load = None
    for k, (x, k_true, wheel, defl, load) in enumerate(data):
        if last_load is None:
            est.reset(wheel, defl, load)
        else:
            est.predict(dt, last_load)
            if on_step is not None:
                wheel, defl = on_step(k, est, wheel, defl)
            est.update('wheel', wheel)
            est.update('deflection', defl)
        last_load = load
        e = est.estimate()
        out.append((x[1], e.sinkage_m, wheel[0] - defl[0], e.stiffness_n_per_m / k_true))
    return np.array(out)


@pytest.fixture
def soils(profiles):
    return profiles


def test_transition_is_the_core_zoh(profiles):
    """The filter's transition at its (K, mass scale) equals core.model's exact ZOH."""
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    for theta, mu in ((math.log(2e5), 0.0), (math.log(2.05e6), 0.3), (math.log(5e4), -0.8)):
        est._ekf.x[6], est._ekf.x[7] = theta, mu
        ad, bd, *_ = est.model.transition(0.005, theta, mu)
        a, b = state_matrices(est.elements)
        ad_ref, bd_ref = discretise(a, b, 0.005)
        np.testing.assert_allclose(ad, ad_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(bd, bd_ref, rtol=1e-9, atol=1e-15)
    # Between refreshes (|d theta|, |d mu| <= refresh_tolerance = 0.01) the first-order
    # correction is within O(tolerance^2) = 1e-4 (relative) of the exact ZOH.
    ad, bd, *_ = est.model.transition(0.005, theta + 0.009, mu - 0.009)
    est._ekf.x[6], est._ekf.x[7] = theta + 0.009, mu - 0.009
    ad_ref, bd_ref = discretise(*state_matrices(est.elements), 0.005)
    assert np.max(np.abs(ad - ad_ref)) / np.max(np.abs(ad_ref)) < 1e-4
    assert np.max(np.abs(bd - bd_ref)) / np.max(np.abs(bd_ref)) < 1e-4


def test_soil_acceleration_is_the_core_model_s(profiles):
    """The soil's and sub-soil's accelerations the motion noise takes are core.model's
    (A x + B u, rows Zs'' and Zss'') at the filter's stiffness and mass scale, in contact and
    airborne (1e-12 relative: the same products summed in another order)."""
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    rng = np.random.default_rng(4)
    for contact in (True, False):
        for theta, mu in ((math.log(2e5), 0.0), (math.log(3e7), 0.4), (math.log(5e4), -0.8)):
            x = rng.normal(0.0, 0.02, 6)
            u = np.array([F_NOM + rng.normal(0.0, 2e3), rng.normal(0.0, 500.0)])
            a, b = state_matrices(est.model.elements(theta, mu), contact)
            ref = (a @ x + b @ u)[4:]
            got = est.model.soil_acceleration(x, u, theta, mu, contact)
            scale = np.max(np.abs(a[4:] * x)) + np.max(np.abs(b[4:] * u))      # largest term
            assert np.max(np.abs(np.array(got) - ref)) <= 1e-12 * scale, (contact, theta, mu)


def test_propagate_applies_the_transition_to_the_state_and_inputs(profiles):
    """What a prediction takes from the model in one stacked product (propagate) is the
    transition's matrices applied to x and u: Ad, Ad x + Bd u and the Jacobian's ln K and mu
    columns, at the reference and corrected to first order between refreshes, in and out of
    contact. (The same sums of the same products: 1e-13 relative allows a BLAS that orders a
    row's six terms otherwise.)"""
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    x = np.array([0.061, 0.031, 0.009, 0.02, -0.013, 0.004])
    u = np.array([16_929.0, -250.0])
    theta, mu = math.log(3e5), 0.2
    for contact in (True, False):
        for d in (0.0, 0.002, -0.004, 0.02):        # 0.02: past the refresh tolerance
            ad, bd, dad_t, dbd_t, dad_m, dbd_m = est.model.transition(
                0.001, theta + d, mu - d, contact)
            got = est.model.propagate(0.001, theta + d, mu - d, contact, x, u)
            for value, ref in zip(got, (ad, ad @ x + bd @ u, dad_t @ x + dbd_t @ u,
                                        dad_m @ x + dbd_m @ u)):
                np.testing.assert_allclose(value, ref, rtol=1e-13, atol=0.0)


@pytest.mark.parametrize('soil', ['dry_sand_lll', 'lete_sand', 'sandy_loam_michigan_11'])
def test_converges_on_seeded_data(profiles, soil):
    """K within 3 % and sinkage RMSE at most half the raw sensor error after the transient.

    The nominal profile is paper_loose_sand (= dry_sand_lll): lete_sand (K 12.6 times
    stiffer, soil masses 35 % heavier) and michigan_11 (masses 45 % lighter) test the
    estimation with wrong priors.
    """
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    out = run(est, measurements(profiles[soil], 4.0, seed=1))
    late = out[-400:]                                  # the last 2 s
    assert abs(late[-1, 3] - 1.0) < 0.03
    assert np.max(np.abs(late[:, 3] - 1.0)) < 0.05
    rmse = np.sqrt(np.mean((late[:, 1] - late[:, 0]) ** 2))
    raw = np.sqrt(np.mean((late[:, 2] - late[:, 0]) ** 2))
    assert raw == pytest.approx(math.sqrt(2) * POS, rel=0.15)
    assert rmse <= 0.5 * raw
    e = est.estimate()
    assert e.valid and 0.0 < e.stiffness_sigma_n_per_m < 0.03 * e.stiffness_n_per_m


def test_gating_rejects_injected_10_sigma_outliers(profiles):
    """Isolated 10-sigma outliers are gated and leave the estimate where it was."""
    soil = profiles['dry_sand_lll']
    injected = []
    results = []

    def inject(k, est, wheel, defl):
        if k > 300 and k % 20 == 0:
            wheel = wheel.copy()
            wheel[0] += 10 * POS * (1 if (k // 20) % 2 else -1)
            injected.append(k)
            before = est.estimate().sinkage_m
            res = est.update('wheel', wheel)
            results.append((res, before, est.estimate().sinkage_m))
            wheel = wheel.copy()
            wheel[0] = np.nan      # the outlier was already offered; skip the normal update
        return wheel, defl

    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    clean = run(SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand'])),
                measurements(soil, 3.0, seed=2))
    out = run(est, measurements(soil, 3.0, seed=2), on_step=inject)
    assert len(injected) >= 10
    for res, before, after in results:
        assert not res.accepted and res.reason == 'gated'
        assert res.nis > est.config.gating.gate_chi2
        assert after == before
    # Skipping the rejected samples costs almost nothing against the clean run.
    assert np.max(np.abs(out[-200:, 1] - clean[-200:, 1])) < 0.2e-3
    assert est.counters['gated'] == len(injected)


def test_non_finite_and_impossible_never_reach_the_output(profiles):
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    data = list(measurements(profiles['dry_sand_lll'], 1.5, seed=3))
    run(est, data)
    x_before = est.x
    for z, reason in (([math.nan, 0.0], 'non_finite'), ([0.1, math.inf], 'non_finite'),
                      ([-math.inf], 'non_finite'), ([5.0, 0.0], 'impossible'),
                      ([0.1, 100.0], 'impossible'), ([0.1, 0.0, 0.0], 'wrong_length')):
        for sensor in ('wheel', 'deflection'):
            res = est.update(sensor, z)
            assert not res.accepted and res.reason == reason
    np.testing.assert_array_equal(est.x, x_before)
    with pytest.raises(ParameterError, match='not finite'):
        est.predict(0.005, math.nan)
    with pytest.raises(ParameterError, match='dt'):
        est.predict(math.nan, F_NOM)
    e = est.estimate()
    assert all(math.isfinite(v) for v in (e.sinkage_m, e.sinkage_sigma_m, e.deflection_m,
                                          e.stiffness_n_per_m, e.stiffness_sigma_n_per_m))
    assert np.all(np.isfinite(e.state)) and np.all(np.isfinite(e.state_sigma))


def test_covariance_stays_symmetric_positive_definite(profiles):
    """Through a load step and a terrain change, P is symmetric with eigenvalues > 0."""
    worst = []

    def check(k, est, wheel, defl):
        p = est.P
        np.testing.assert_array_equal(p, p.T)
        worst.append(np.min(np.linalg.eigvalsh(p)))
        return wheel, defl

    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    run(est, measurements(profiles['paper_dense_sand'], 4.0, seed=4,
                          change=(2.0, profiles['paper_loose_sand'])), on_step=check)
    assert min(worst) > 0.0


def test_terrain_change_dense_to_loose(profiles):
    """After dense -> loose sand, K is within 5 % of the new soil within 2 s."""
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    out = run(est, measurements(profiles['paper_dense_sand'], 5.0, seed=5,
                                change=(2.5, profiles['paper_loose_sand'])))
    t = (np.arange(len(out)) + 1) * 5e-3
    assert abs(out[np.searchsorted(t, 2.45), 3] - 1.0) < 0.05          # before the change
    after = t >= 4.5
    assert np.max(np.abs(out[after, 3] - 1.0)) < 0.05
    assert est.reinit_reasons.get('persistent_rejection', 0) >= 1     # change detected


def test_reinitialises_after_forced_divergence(profiles):
    est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
    data = list(measurements(profiles['dry_sand_lll'], 2.0, seed=6))
    run(est, data)
    # A non-finite state (e.g. a corrupted update) is detected at the next step.
    est._ekf.x[1] = math.nan
    est.predict(0.005, F_NOM)
    assert est.reinit_reasons.get('non_finite_state') == 1
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P))
    # After the re-initialisation on the last measurements the filter tracks again.
    e = est.estimate()
    assert abs(e.sinkage_m - data[-1][0][1]) < 3e-3
    # A finite but absurd state (metres of sinkage) is divergence too.
    est._ekf.x[2] = 50.0
    est.predict(0.005, F_NOM)
    assert est.reinit_reasons.get('state_out_of_range') == 1
    assert abs(est.estimate().sinkage_m - data[-1][0][1]) < 3e-3
    # A covariance that is not positive definite is detected too.
    est._ekf.P[0, 0] = -1.0
    est.predict(0.005, F_NOM)
    assert est.reinit_reasons.get('covariance_not_pd') == 1
    # Persistently inconsistent innovations (the filter told the sensors are 100 times
    # better than they are) are NIS divergence: reported and re-initialised.
    est = SoilStiffnessEKF(EstimatorConfig(
        soil=profiles['paper_loose_sand'],
        noise=Noise(wheel_position_m=5e-6, deflection_m=5e-6, wheel_velocity_mps=1e-4,
                    deflection_rate_mps=1e-4),
        gating=Gating(nis_window=50, gate_chi2=1e6)))
    run(est, data)
    assert est.counters.get('divergence_nis', 0) >= 1
    assert est.reinit_reasons.get('nis_divergence', 0) >= 1


def test_gate_threshold_and_nis_bounds():
    g = Gating(gate_chi2=30.0, nis_window=100, nis_alpha=0.01)
    # Same false-rejection probability for a 1-D update: exp(-15) for 2 dof.
    from scipy.stats import chi2
    assert chi2.sf(g.threshold(1), 1) == pytest.approx(math.exp(-15.0), rel=1e-6)
    lo, hi = g.nis_bounds(2)
    assert lo < 2.0 < hi and hi - lo < 1.5
    with pytest.raises(ParameterError, match='gate_chi2'):
        Gating(gate_chi2=0.5)
    with pytest.raises(ParameterError, match='wheel_position_m'):
        Noise(wheel_position_m=-1.0)


def closed_loop_with_late_plant(profiles, delay_s, force_input, seed=3, t_end=8.0):
    """Loose sand, the shipped force gains answering the filter's estimates at 200 Hz; the
    plant obeys the commands only ``delay_s`` after the filter starts (t = 1 s; the two-wheel
    soak failure: commands published before discovery matched the plant). The filter is
    given the force the plant applied, measured with 50 N noise (``'measured'``), or the
    commanded one (``'command'``). Returns (mean K ratio over the last 0.5 s, counters)."""
    soil = profiles['paper_loose_sand']
    plant = Plant(PlantConfig(soil=soil))
    ctrl = SinkageController(controller_config(DEFAULT_GAINS['force'], 'force', plant.config))
    est = SoilStiffnessEKF(EstimatorConfig(soil=soil, noise=Noise(force_noise_n=LOAD)))
    rng = np.random.default_rng(seed)
    command, previous, ratios = 0.0, None, []
    for i in range(int(round(t_end / 1e-3))):
        load = F_NOM if i * 1e-3 >= 0.5 else 0.0
        applied = command if i * 1e-3 >= 1.0 + delay_s else 0.0
        x = plant.step(1e-3, load, applied)
        t = (i + 1) * 1e-3
        if (i + 1) % 5 or t < 1.0:
            continue
        wheel = np.array([x[0] + rng.normal(0, POS), x[3] + rng.normal(0, VEL)])
        defl = np.array([x[0] - x[1] + rng.normal(0, POS), x[3] - x[4] + rng.normal(0, VEL)])
        inputs = (load + rng.normal(0, LOAD), applied + rng.normal(0, LOAD), command)
        if previous is None:
            est.reset(wheel, defl, inputs[0])
        else:
            est.predict(5e-3, previous[0], previous[1 if force_input == 'measured' else 2])
            est.update('wheel', wheel)
            est.update('deflection', defl)
        previous = inputs
        e = est.estimate()
        command = ctrl.update(e.sinkage_m, e.deflection_m, inputs[0], 5e-3).force_n
        if t > t_end - 0.5:
            ratios.append(e.stiffness_n_per_m / plant.soil_stiffness())
    return float(np.mean(ratios)), est.counters


@pytest.mark.parametrize('delay_s', [0.0, 0.5, 2.0, 4.0])
def test_measured_force_keeps_the_stiffness_when_the_plant_obeys_late(profiles, delay_s):
    """With the applied force as input the filter's model is the plant whatever the command
    does: K within 2 % at 8 s, no clamp, at most 2 model changes (measured: 1.001, 0, 1)."""
    ratio, counters = closed_loop_with_late_plant(profiles, delay_s, 'measured')
    assert abs(ratio - 1.0) < 0.02, ratio
    assert counters.get('stiffness_clamped', 0) == 0
    assert counters.get('model_change', 0) <= 2


def test_commanded_force_loses_the_stiffness_when_the_plant_obeys_late(profiles):
    """The failure the measured force removes: the filter assumes 4 s of commands the plant
    never applied and fights its model (measured: 307 clamps of K and 338 model changes in
    7 s, against none and at most 2 with the measured force; before K was also clamped after
    an update it ended at 0.03 of the truth, now it ends near it only by way of the clamps)."""
    _, counters = closed_loop_with_late_plant(profiles, 4.0, 'command')
    assert counters.get('stiffness_clamped', 0) > 50
    assert counters.get('model_change', 0) > 50
