"""The joint update of one stamp's two measurements (``SoilStiffnessEKF.joint_updates``).

Both measurements of a stamp in one stacked filterpy update are the same update as two in
turn (a linear H and independent sensor noises), so the filter with joint updates must give
what the filter without them gives: every update's verdict, NIS and innovation, the state,
the covariance and the counters, through outliers of either sensor, a hold of the
parameters set between the two measurements (a lift-off), measurements out of the usual
order, position-only measurements, a rejected second measurement and reads of the state
between the two. The two filters differ only by rounding (the joint update skips the
symmetrisation between the two); tolerances below are stated with it.
"""

import numpy as np
import pytest

from tyre_soil_ros.core.estimator import EstimatorConfig, SoilStiffnessEKF
from tyre_soil_ros.core.plant import Plant, PlantConfig

F_NOM = 16_929.0
DT = 5e-3


def stream(soil, n, seed=3):
    """n stamps at 200 Hz of (wheel z, deflection z, load) on the core plant, the load
    stepping 0 -> F_NOM at stamp 100 (the simulator's noise: 0.5 mm, 10 mm/s, 50 N)."""
    rng = np.random.default_rng(seed)
    plant = Plant(PlantConfig(soil=soil))
    out = []
    for k in range(n):
        load = F_NOM if k >= 100 else 0.0
        for _ in range(5):
            x = plant.step(1e-3, load, 0.0)
        out.append(([x[0] + rng.normal(0, 5e-4), x[3] + rng.normal(0, 0.01)],
                    [x[0] - x[1] + rng.normal(0, 5e-4), x[3] - x[4] + rng.normal(0, 0.01)],
                    load + rng.normal(0, 50.0)))
    return out


def stamp(est, k, wheel, deflection, load):
    """One stamp's predict and updates, with the events the test puts at stamps k; returns
    the update results and whether the state is read after the stamp."""
    est.predict(DT, load)
    wheel, deflection = list(wheel), list(deflection)
    if k == 150:
        wheel[0] += 0.02                    # a wheel outlier: gated on its own NIS
    if k == 160:
        deflection[0] += 0.02               # a deflection outlier: gated on its conditional NIS
    if k in (200, 201, 202):
        deflection[0] += 3e-3               # an offset the wheel's update shifts
    order = [('wheel', wheel), ('deflection', deflection)]
    if k % 50 == 7:
        order.reverse()                     # the deflection first
    if k % 50 == 13:
        order = [(s, z[:1]) for s, z in order]          # position only
    if k % 50 == 19:
        order[1] = (order[1][0], [float('nan'), 0.0])   # the second rejected
    if k % 50 == 23:
        order.insert(1, ('wheel', wheel))               # the same sensor twice
    results = []
    for i, (sensor, z) in enumerate(order):
        if i == 1 and k % 50 == 29:
            est.hold_parameters = True                  # a lift-off between the two
        if i == 1 and k % 50 == 31:
            est.estimate()                              # a read between the two
        if i == 1 and k % 50 == 37:
            est.snapshot()
        results.append(est.update(sensor, z))
    if k % 50 == 30:
        est.hold_parameters = False
    return results, k % 3 == 0 or k % 50 in (19, 20)


def filters(profiles, data):
    """The filter without joint updates and the filter with them, reset on data[0]."""
    out = []
    for joint in (False, True):
        est = SoilStiffnessEKF(EstimatorConfig(soil=profiles['paper_loose_sand']))
        est.joint_updates = joint
        est.reset(*data[0])
        out.append(est)
    return out


@pytest.fixture(scope='module')
def lockstep(profiles):
    """Both filters over the same stream, the joint one put back on the other's state
    before each stamp: (stamp, results in turn, joint results, states after), and the
    filters."""
    data = stream(profiles['paper_loose_sand'], 700)
    seq, joint = filters(profiles, data)
    rows = []
    for k, (wheel, deflection, load) in enumerate(data[1:], start=1):
        joint.restore(seq.snapshot())
        a, _ = stamp(seq, k, wheel, deflection, load)
        b, _ = stamp(joint, k, wheel, deflection, load)
        rows.append((k, a, b, ((seq.x, seq.P), (joint.x, joint.P))))
    return (seq, joint), rows


def test_each_stamp_jointly_is_the_updates_in_turn(lockstep):
    """From the same state, a stamp's updates give the same verdicts, NIS, innovations,
    state and covariance: to rounding (measured: x within 2e-12 of itself or of 1e-9,
    P within 3e-16 of its largest entry)."""
    (seq, joint), rows = lockstep
    for k, a, b, ((xa, pa), (xb, pb)) in rows:
        assert [r.reason for r in b] == [r.reason for r in a], k
        for ra, rb in zip(a, b):
            assert rb.nis == pytest.approx(ra.nis, rel=1e-9, abs=1e-12, nan_ok=True), k
            np.testing.assert_allclose(rb.innovation, ra.innovation, rtol=0, atol=1e-13)
        np.testing.assert_allclose(xb, xa, rtol=1e-10, atol=1e-14)
        assert np.max(np.abs(pb - pa)) <= 1e-13 * np.max(np.abs(pa)), k
    counters = dict(joint.counters)
    taken = counters.pop('joint_updates')
    assert counters == seq.counters
    # The stream exercises what the joint update must reproduce; most stamps are joint.
    for key in ('gated', 'parameters_held', 'mass_considered', 'non_finite'):
        assert seq.counters.get(key, 0) > 0, key
    assert 0.8 * len(rows) < taken < len(rows), taken


def test_over_a_run_the_joint_filter_is_the_filter(profiles):
    """Run on their own, the two filters take the same verdicts at every update and end
    within a millionth of the state's standard deviation of each other (rounding grows
    through the filter's nonlinearity: measured 4e-6 relative on the smallest components,
    within 1e-8 of a sigma), with held updates carried over predictions."""
    data = stream(profiles['paper_loose_sand'], 700)
    seq, joint = filters(profiles, data)
    for k, (wheel, deflection, load) in enumerate(data[1:], start=1):
        a, read = stamp(seq, k, wheel, deflection, load)
        b, _ = stamp(joint, k, wheel, deflection, load)
        assert [r.reason for r in b] == [r.reason for r in a], k
        if read:
            sigma = np.sqrt(np.diag(seq.P))
            assert np.all(np.abs(joint.x - seq.x) <= 1e-6 * sigma), k
    assert np.max(np.abs(joint.P - seq.P)) <= 1e-6 * np.max(np.abs(seq.P))


def test_the_second_update_falls_back_where_it_must(lockstep):
    """The deflection outlier (gated on its NIS conditional on the wheel), the lift-off
    between the two and the read between them leave the stamp to the updates in turn; a
    swapped order and position-only measurements are taken jointly."""
    _, rows = lockstep
    by_stamp = {k: (seq, joint) for k, seq, joint, _ in rows}
    assert [r.reason for r in by_stamp[160][1]] == ['ok', 'gated']
    assert [r.reason for r in by_stamp[150][1]][0] == 'gated'
    assert [r.reason for r in by_stamp[207][1]] == ['ok', 'ok']
    assert by_stamp[213][1][0].dof == 1 and by_stamp[213][1][1].dof == 1


def test_a_held_update_is_applied_by_any_read(profiles):
    """After one sensor's update alone the filter reads as if it had been applied: state,
    covariance, estimate and snapshot equal those of the filter without joint updates."""
    data = stream(profiles['paper_loose_sand'], 150)
    seq, joint = filters(profiles, data)
    joint.joint_updates = False                 # the same path: the same numbers, bit for bit
    for est in (seq, joint):
        for wheel, deflection, load in data[1:]:
            est.predict(DT, load)
            est.update('wheel', wheel)
            est.update('deflection', deflection)
    joint.joint_updates = True
    for est in (seq, joint):
        est.predict(DT, F_NOM)
        est.update('wheel', data[-1][0])
    assert joint._pending is not None                   # held, not yet applied
    np.testing.assert_allclose(joint.x, seq.x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(joint.P, seq.P, rtol=1e-12, atol=1e-18)
    assert joint._pending is None
    assert joint.estimate().sinkage_m == pytest.approx(seq.estimate().sinkage_m, rel=1e-12)
