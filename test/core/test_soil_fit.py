"""Bekker k and n from (pressure, sinkage) samples (core/soil_fit.py): the posterior with the
library's prior on 1/n against its closed form, the nominal n without a pressure span, the
issue's target against the pressure plant, honest uncertainty, bad input."""

import math

import numpy as np
import pytest

from tyre_soil_ros.core.errors import ParameterError
from tyre_soil_ros.core.params import FEDA
from tyre_soil_ros.core.plant import Plant, PlantConfig
from tyre_soil_ros.core.profiles import load_profiles
from tyre_soil_ros.core.soil import identify
from tyre_soil_ros.core.soil_fit import ground_pressure_pa, LAW_SPREAD, SoilFit, SoilFitConfig

F = 16_929.0
LIBRARY = load_profiles()
#: Sensor-like noise of the simulator defaults: sinkage = wheel - deflection, two 0.5 mm
#: position sensors (0.7 mm); pressure 1 kPa; load 50 N.
SINKAGE_NOISE_M, PRESSURE_NOISE_KPA, LOAD_NOISE_N = 7e-4, 1.0, 50.0


def soft_soils():
    """The soft soils of the library: sinkage at 276 kPa and the nominal load between 10 mm
    and half the tyre radius (the others are firm, or the wheel cannot pass them).
    ``paper_loose_sand`` is left out as a copy: the paper's loose sand is LLL dry sand, the
    same Bekker and strength parameters as ``dry_sand_lll`` (asserted below)."""
    return [name for name, s in LIBRARY.items() if name != 'paper_loose_sand'
            and 0.010 <= identify(s, FEDA, 276.0, F).sinkage_m <= FEDA.radius_m / 2]


def test_soft_soils_are_the_expected_ones():
    assert soft_soils() == ['dry_sand_lll', 'sandy_loam_lll_15', 'sandy_loam_michigan_11',
                            'clayey_soil_thailand_38', 'clayey_soil_thailand_55',
                            'upland_sandy_loam_51', 'rubicon_sandy_loam_43',
                            'north_gower_clayey_loam_46', 'grenville_loam_24']
    a, b = LIBRARY['paper_loose_sand'], LIBRARY['dry_sand_lll']
    for key in ('n', 'kc', 'kphi', 'cohesion_pa', 'friction_angle_deg'):
        assert getattr(a, key) == getattr(b, key), key


def posterior(samples, nominal_n, sigma_m=7e-4):
    """(alpha, beta) of ln z = alpha + beta ln q by weighted least squares with one more
    observation, beta = 1/nominal_n with sigma LAW_SPREAD / nominal_n (the prior), solved
    by numpy's lstsq: an implementation independent of SoilFit's sufficient statistics."""
    rows, rhs = [], []
    for p, load, z in samples:
        w = z / sigma_m                                  # 1 / sigma of ln z
        rows.append([w, w * math.log(float(ground_pressure_pa(FEDA, p, load)))])
        rhs.append(w * math.log(z))
    prior = nominal_n / LAW_SPREAD
    rows.append([0.0, prior])
    rhs.append(prior / nominal_n)
    return np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]


def test_ground_pressure_is_the_identification_patch():
    for p in (120.0, 276.0, 600.0):
        ident = identify(LIBRARY['dry_sand_lll'], FEDA, p, F)
        assert float(ground_pressure_pa(FEDA, p, F)) == pytest.approx(
            F / ident.contact_area_m2, rel=1e-12)


def test_noise_free_samples_at_two_pressures_recover_k_and_n():
    soil = LIBRARY['sandy_loam_michigan_11']
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'], tyre=FEDA)
    for p in (276.0, 250.0, 226.0):              # sigma 1 um: n identifiable from 3 samples
        fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m, sigma_m=1e-6)
    est = fit.estimate()
    assert est.n_identified and est.n_source == 'fit'
    # The prior's weight against 3 samples of 1 um: a pull of 3e-8 of the way to the
    # nominal's n (its information 2.5 against the samples' 7e7 on beta).
    assert est.n == pytest.approx(soil.n, rel=1e-6)
    assert est.k == pytest.approx(soil.modulus(FEDA.width_m), rel=1e-5)
    z = fit.predict_sinkage_m(np.array([100.0, 700.0]), F)
    assert z == pytest.approx([identify(soil, FEDA, p, F).sinkage_m for p in (100.0, 700.0)],
                              rel=1e-6)


@pytest.mark.parametrize('name, span_kpa', [('paper_dense_sand', 35.0),
                                            ('paper_dense_sand', 70.0),
                                            ('rubicon_sandy_loam_43', 50.0)])
def test_beyond_the_span_n_is_the_posterior_with_the_librarys_prior(name, span_kpa):
    """The closed form (:func:`posterior`) of noisy samples over a pressure span: the fit's
    alpha and beta equal it; n lies between the nominal's and the data's own (prior-free)
    n, flagged by its relative sigma; its sigma is the posterior's. On dense sand over 35 kPa
    the data's n alone is uncertain (above 10 %): n is 'shrunk', not the nominal."""
    soil, nominal = LIBRARY[name], LIBRARY['paper_loose_sand']
    rng = np.random.default_rng(3)
    fit = SoilFit(nominal=nominal, tyre=FEDA)
    samples = []
    for p in np.linspace(276.0, 276.0 - span_kpa, 150):
        # 0.5 mm of noise against the stated 0.7 mm: the Birge ratio stays out of play
        z = identify(soil, FEDA, p, F).sinkage_m + rng.normal(0.0, 5e-4)
        samples.append((p, F, z))
        fit.add(*samples[-1])
    est = fit.estimate()
    alpha, beta = posterior(samples, nominal.n)
    assert est.chi2_reduced < 1.0
    assert (est.alpha, est.beta) == pytest.approx((alpha, beta), rel=1e-9, abs=1e-9)
    x = np.log([float(ground_pressure_pa(FEDA, p, f)) for p, f, _ in samples])
    y = np.log([z for _, _, z in samples])
    w = np.array([z for _, _, z in samples]) ** 2
    n_data = 1.0 / np.polyfit(x, y, 1, w=np.sqrt(w))[0]
    assert min(n_data, nominal.n) < est.n < max(n_data, nominal.n)
    assert est.n_sigma / est.n == pytest.approx(math.sqrt(est.covariance[1][1]) * est.n,
                                                rel=1e-12)
    assert est.n_identified == (est.n_sigma <= 0.1 * est.n)
    assert est.n_source == ('fit' if est.n_identified else 'shrunk')
    if name == 'paper_dense_sand' and span_kpa == 35.0:
        assert not est.n_identified
    assert abs(est.n - soil.n) <= 3.0 * est.n_sigma


def test_n_moves_continuously_from_the_nominal_to_the_data_as_the_span_grows():
    """No jump at the sigma threshold: n after each sample of a CTIS ramp on dense sand
    changes by less than its own sigma from one sample to the next once the span counts."""
    soil, nominal = LIBRARY['paper_dense_sand'], LIBRARY['paper_loose_sand']
    rng = np.random.default_rng(5)
    fit = SoilFit(nominal=nominal, tyre=FEDA)
    history = []
    for p in np.linspace(276.0, 150.0, 400):
        fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m + rng.normal(0.0, 7e-4))
        history.append(fit.estimate())
    sources = [e.n_source for e in history]
    assert sources[0] == 'nominal' and 'shrunk' in sources and sources[-1] == 'fit'
    assert sources.index('fit') > sources.index('shrunk') > sources.index('nominal')
    counted = [e for e in history if e.n_source != 'nominal']
    steps = [abs(b.n - a.n) / a.n_sigma for a, b in zip(counted, counted[1:])]
    assert max(steps) < 1.0
    assert abs(history[-1].n - soil.n) <= 3.0 * history[-1].n_sigma


def test_one_pressure_keeps_the_nominal_n_flagged():
    soil = LIBRARY['dry_sand_lll']
    fit = SoilFit(nominal=soil, tyre=FEDA)
    z = identify(soil, FEDA, 276.0, F).sinkage_m
    for _ in range(10):
        fit.add(276.0, F, z)
    est = fit.estimate()
    assert not est.n_identified and est.n_source == 'nominal'
    # n's sigma is the prior's: the library's spread of 1/n, to first order in n.
    assert est.n == soil.n and est.n_sigma == pytest.approx(LAW_SPREAD * soil.n, rel=1e-12)
    # With the right n, k is exact from a single pressure.
    assert est.k == pytest.approx(soil.modulus(FEDA.width_m), rel=1e-9)
    # sigma_k: n sigma_alpha k, sigma_alpha = sigma_ln_z / sqrt(N) = (0.7 / 103.7) / sqrt(10).
    assert est.k_sigma / est.k == pytest.approx(1.1 * 7e-4 / z / math.sqrt(10), rel=1e-6)


def test_three_noisy_samples_do_not_identify_n():
    # 0.7 mm on ~55 mm over a 50 kPa span: sigma_n / n far above 0.1, so n stays nominal.
    soil = LIBRARY['sandy_loam_michigan_11']
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'], tyre=FEDA)
    for p in (276.0, 250.0, 226.0):
        fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m)
    assert not fit.estimate().n_identified


def test_a_small_pressure_move_does_not_identify_n():
    soil = LIBRARY['dry_sand_lll']
    fit = SoilFit(nominal=LIBRARY['sandy_loam_lll_15'], tyre=FEDA)
    for p in (276.0, 266.0):                       # 10 kPa: below the 30 kPa span
        fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m)
    est = fit.estimate()
    assert not est.n_identified and est.n == 0.7 and est.pressure_span_kpa == 10.0


def _plant_run(name, seed, p1=276.0, p2=226.0, dt=0.02, t1=3.0, t2=25.0):
    """The pressure plant on a soil at p1, then one CTIS move to p2; noisy samples fitted."""
    soil = LIBRARY[name]
    plant = Plant(PlantConfig(soil=soil, tyre=FEDA, kind='pressure', pressure_kpa=p1,
                              nominal_load_n=F))
    plant.patch_deflection_m = plant.static_patch_deflection(F)
    plant.x = plant.static_state(F)
    rng = np.random.default_rng(seed)
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'], tyre=FEDA)
    for setpoint, duration in ((p1, t1), (p2, t2)):
        for _ in range(int(round(duration / dt))):
            plant.step(dt, F, 0.0, setpoint)
            fit.add(plant.pressure_kpa + rng.normal(0.0, PRESSURE_NOISE_KPA),
                    F + rng.normal(0.0, LOAD_NOISE_N),
                    plant.sinkage_m + rng.normal(0.0, SINKAGE_NOISE_M))
    ps = np.linspace(plant.config.ctis.pressure_min_kpa, plant.config.ctis.pressure_max_kpa,
                     61)
    truth = []
    for p in ps:                                   # the plant's own steady state at p
        plant.pressure_kpa = p
        truth.append(plant.static_state(F)[1])
    return fit, ps, np.array(truth)


@pytest.mark.parametrize('name', soft_soils())
def test_one_50_kpa_change_predicts_sinkage_across_the_ctis_range_within_10_percent(name):
    """Issue 17 target: after one pressure change of >= 50 kPa (276 -> 226 kPa, 10 kPa/s
    CTIS), the predicted steady sinkage at 100-700 kPa (the CTIS range, 61 pressures) is
    within 10 % of the plant's. Samples: the plant's state with sensor-like noise; the
    estimator's own samples: test/loop/test_planner_soil_estimate.py."""
    fit, ps, truth = _plant_run(name, seed=17)
    est = fit.estimate()
    assert est.n_identified, name
    assert ps[0] == 100.0 and ps[-1] == 700.0
    error = np.max(np.abs(fit.predict_sinkage_m(ps, F) / truth - 1.0))
    print(f'{name}: worst predicted sinkage error {error * 100:.2f} %')
    assert error <= 0.10, (name, error)
    soil = LIBRARY[name]
    assert abs(est.n - soil.n) <= 4.0 * est.n_sigma, (name, est.n, est.n_sigma)
    assert abs(math.log(est.k / soil.modulus(FEDA.width_m))) <= 4.0 * est.k_sigma / est.k


def test_the_stated_uncertainty_covers_the_prediction_error():
    """Over seeds, the true steady sinkage at 100 kPa lies inside the 2-sigma prediction band
    in most runs (the covariance is WLS scaled by the reduced chi-square; not smaller)."""
    inside = 0
    seeds = range(8)
    for seed in seeds:
        fit, ps, truth = _plant_run('dry_sand_lll', seed=seed, t2=20.0)
        est = fit.estimate()
        ln_z, sigma = est.predict_log_sinkage(ground_pressure_pa(FEDA, ps[0], F))
        inside += abs(float(ln_z) - math.log(truth[0])) <= 2.0 * float(sigma)
    assert inside >= 6


def test_forgetting_follows_a_soil_change():
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'], tyre=FEDA,
                  config=SoilFitConfig(forgetting=0.95))
    for soil in (LIBRARY['dry_sand_lll'], LIBRARY['rubicon_sandy_loam_43']):
        for i in range(400):
            p = 276.0 - 60.0 * (i % 2)
            fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m)
    est = fit.estimate()
    # Noise-free samples, stated at 0.7 mm: the posterior is the new soil's law up to the
    # prior's pull (its closed form: the last samples, weighted by the forgetting).
    assert est.n_identified
    assert est.n == pytest.approx(0.66, rel=0.01) and abs(est.n - 0.66) < est.n_sigma
    assert est.k == pytest.approx(LIBRARY['rubicon_sandy_loam_43'].modulus(FEDA.width_m),
                                  rel=0.02)


def test_fitted_soil_drops_into_the_optimiser():
    from tyre_soil_ros.core.mobility import MobilityModel, optimise
    soil = LIBRARY['rubicon_sandy_loam_43']
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'], tyre=FEDA)
    for p in (276.0, 248.0, 220.0):
        fit.add(p, F, identify(soil, FEDA, p, F).sinkage_m, sigma_m=1e-6)
    fitted = fit.estimate().soil(LIBRARY['dry_sand_lll'])
    model = MobilityModel(tyre=FEDA)
    a = optimise(fitted, F, 30.0, 276.0, model)
    b = optimise(soil, F, 30.0, 276.0, model)
    assert a.optimal_pressure_kpa == pytest.approx(b.optimal_pressure_kpa, rel=1e-9)
    assert a.compaction_optimal_n == pytest.approx(b.compaction_optimal_n, rel=1e-6)


@pytest.mark.parametrize('args, match', [
    ((-1.0, F, 0.05), 'SoilFit.pressure_kpa = -1 is out of range'),
    ((276.0, math.nan, 0.05), 'SoilFit.load_n = nan is not finite'),
    ((276.0, F, math.nan), 'SoilFit.sinkage_m = nan is not finite'),
])
def test_bad_samples(args, match):
    fit = SoilFit(nominal=LIBRARY['dry_sand_lll'])
    with pytest.raises(ParameterError, match=match):
        fit.add(*args)
    assert fit.samples == 0


def test_no_estimate_before_samples_and_bad_config():
    with pytest.raises(ParameterError, match='no samples'):
        SoilFit(nominal=LIBRARY['dry_sand_lll']).estimate()
    with pytest.raises(ParameterError, match='SoilFitConfig.forgetting = 0 is out of range'):
        SoilFitConfig(forgetting=0.0)
    with pytest.raises(ParameterError, match='SoilFitConfig.sinkage_sigma_m'):
        SoilFitConfig(sinkage_sigma_m=-1.0)
