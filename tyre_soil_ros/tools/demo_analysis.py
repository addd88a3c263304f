"""The main job's drive and its analysis, ROS-free: what ``make demo`` runs and measures.

The demo (``tyre_soil_ros/demo.py``) runs the loop on ROS topics three times on one drive and
records it; the numbers are computed here from plain arrays, so that the same analysis runs
on a plant-rate simulation without DDS (``test/loop/test_demo_analysis.py``).

* **The drive** (:data:`SPEED_POINTS`, :data:`TERRAIN`): road at 60 km/h, braking to
  10 km/h, loose sand, then the road again at 30 km/h. The road is the library's
  ``paper_dense_sand`` (8.2 mm Bekker sinkage at 276 kPa and 16 929 N): the firmest library
  soil the estimator can fit. The two WES clays sink less than 0.002 mm, below the 1 mm
  under which the estimator takes no Bekker sample (``core/bekker_online.py``), so on them
  the planner would never get a soil estimate. On dense sand the compaction resistance is
  still about half of the total (195 of 364 N at 276 kPa), so this road is a firm unpaved
  track, not asphalt.
* **The runs** (:data:`RUNS`): passive (no commanding node, 276 kPa held), the paper's law
  (the PID controller, ``bringup --mode paper``, pressure actuation, capped at the nominal
  276 kPa so that it never inflates on firm ground) and the mobility-optimal planner
  (``bringup --mode optimal``). The passive run is deterministic in simulated time; the two
  commanding runs depend on the sensor noise and on when each command arrives, and run
  once each (one noise seed): :data:`AGREE` is the difference below which two runs are
  said to agree.
* **Plant rate.** Every figure comes from the ground truth of every plant step (1 kHz): the
  simulator writes it to its ``truth_log_file`` (:func:`read_truth_log`), and
  :func:`coverage` checks that every step is there. Not over DDS: recorded at 1 kHz on a
  loaded 2-core machine, the reliable depth-10 ``ground_truth/*`` topics lost up to 2652 of
  55000 samples in a run (measured); the topics stay at their 100 Hz for the bags.
* **Resistance and energy** are ``core.mobility``'s formulas evaluated on that truth
  (:func:`resistance`): the compaction resistance Rc = b k z^(n+1)/(n+1) with the true
  sinkage z and the Bekker k, n of the soil under the wheel at that time, plus the flexing
  loss Rf = f0 F (p/p0)^alpha at the true pressure and the wheel load (the planner's
  default ``FlexingLoss``, whose f0 is an assumption). Energy per km of a segment is
  the integral of R v dt over the distance (1 N = 1 kJ/km): transients count, the steady
  values are the means of the segment's last :data:`TAIL_S`.
* **Limits** are the planner's defaults (``schemas/planner.py``): the tyre is below the
  speed minimum when its true pressure is more than :data:`PRESSURE_TOLERANCE_KPA` below
  p_min(v, F) at the true speed, and too deflected when its true deflection exceeds the
  maximum deflection by more than :data:`DEFLECTION_TOLERANCE_M`.
"""

import math
import textwrap

import numpy as np

from ..core.params import TYRES
from ..core.profiles import LOOP_SOIL, load_profiles, PAPER_LOOSE_SAND
from ..core.soil import contact_length
from ..schemas import planner as planner_schema
from ..schemas.simulator import build_load, build_speed, SCHEMA

#: The road and the sand (see the module docstring for the choice of road).
ROAD_SOIL = LOOP_SOIL
SAND_SOIL = PAPER_LOOSE_SAND
#: The load step comes a few seconds in, so that the recorder has discovered every topic
#: before it (the simulator does not wait for subscribers; measured on the loaded 2-core
#: machine: the first truth sample arrived at up to 2.75 s of simulated time).
LOAD_TIME_S = 5.0
#: The drive: (simulated time s, speed km/h), linear in between (the simulator's 'profile'
#: speed scenario). Braking 60 -> 10 km/h in 3 s is 4.6 m/s^2, accelerating 10 -> 30 km/h
#: in 3 s 1.9 m/s^2 [assumption: a firm stop before sand, a brisk start out of it].
SPEED_POINTS = ((0.0, 60.0), (12.0, 60.0), (15.0, 10.0), (52.0, 10.0), (55.0, 30.0))
#: Terrain changes: (simulated time s, soil).
TERRAIN = ((15.0, SAND_SOIL), (52.0, ROAD_SOIL))
DURATION_S = 70.0
#: The segments of the table: key -> (label, start s, end s). They tile the drive from the
#: load step on; each one's steady values are the means of its last TAIL_S. 37 s of sand
#: let both commanding runs settle there (the CTIS: 10 kPa/s behind a 5 s lag); the 18 s of
#: road after it do not let the paper law's re-inflation finish (the demo's length).
SEGMENTS = {'road_fast': ('road, 60 km/h', LOAD_TIME_S, 12.0),
            'sand_slow': ('braking, then loose sand at 10 km/h', 12.0, 52.0),
            'road_slow': ('road again, 30 km/h', 52.0, DURATION_S)}
TAIL_S = 5.0
#: The wheel load after the step (the simulator's default load_n).
LOAD_N = next(p.default for p in SCHEMA if p.name == 'load_n')

#: The runs: label -> (simulator actuation, bringup mode, noise seed). Each run writes
#: OUT/truth_<label>.csv, OUT/bag_<label>, OUT/logs_<label>.
RUNS = {'passive': ('none', 'paper', 0),
        'paper': ('pressure', 'paper', 1),
        'optimal': ('pressure', 'optimal', 1)}
#: Column titles of the printed table.
TITLES = {'passive': 'passive', 'paper': 'paper law', 'optimal': 'planner'}

#: The plant's step (the simulator's internal_step_s) and the rate of its truth log.
PLANT_STEP_S = next(p.default for p in SCHEMA if p.name == 'internal_step_s')
TRUTH_RATE_HZ = 1.0 / PLANT_STEP_S

#: A pressure this far below p_min(v) still counts as that setting: the planner's
#: advisory_tolerance_kpa (the CTIS approaches its setpoint asymptotically).
PRESSURE_TOLERANCE_KPA = next(p.default for p in planner_schema.SCHEMA
                              if p.name == 'advisory_tolerance_kpa')
#: A deflection this far above the limit is not counted: the simulator's default deflection
#: sensor noise (a limit cannot be held closer than it is measured) [assumption].
DEFLECTION_TOLERANCE_M = next(p.default for p in SCHEMA if p.name == 'deflection_noise_m')
#: Two runs agree on an energy per km when they differ by less than this share
#: [assumption: the paper law's steady pressure on loose sand varies by a few kPa between
#: noise seeds on a loaded machine, which moves the resistance there by about 1 %].
AGREE = 0.02
#: Times outside a limit shorter than this are not mentioned in the README's sentences (a
#: terrain change's transient, tens of ms, is not a policy's doing).
MENTION_S = 0.5
#: Settling band of the sinkage (kept for the step-response figures).
SETTLING_BAND = 0.02
#: Gaps in the recorded truth within this time after the load step or a terrain change
#: (where the peaks are) make that segment's peak suspect: :func:`suspect_peaks`.
PEAK_WINDOW_S = 2.0

#: Per-segment quantities: key, label of the printed table, digits.
QUANTITIES = (('energy_kj_per_km', 'energy (kJ/km = mean N)', 0),
              ('steady_resistance_n', 'steady resistance R (N)', 0),
              ('steady_compaction_n', '  of which compaction Rc (N)', 0),
              ('steady_flexing_n', '  of which flexing Rf (N)', 0),
              ('steady_sinkage_mm', 'steady sinkage (mm)', 1),
              ('peak_sinkage_mm', 'peak sinkage (mm)', 1),
              ('steady_deflection_mm', 'steady deflection (mm)', 1),
              ('steady_pressure_kpa', 'steady tyre pressure (kPa)', 1),
              ('steady_ground_pressure_kpa', 'steady ground pressure (kPa)', 1),
              ('below_speed_minimum_s', 'time below p_min(v) (s)', 1),
              ('over_max_deflection_s', 'time above max deflection (s)', 1))
#: Whole-drive quantities (from the load step to the end).
DRIVE_QUANTITIES = (('energy_kj', 'energy (kJ)', 1),
                    ('energy_kj_per_km', 'energy per km (kJ/km)', 0),
                    ('below_speed_minimum_s', 'time below p_min(v) (s)', 1),
                    ('over_max_deflection_s', 'time above max deflection (s)', 1))


def speed_profile():
    """The drive as the simulator's speed_profile strings ("TIME_S:SPEED_MPS")."""
    return [f'{t:g}:{v / 3.6:.12g}' for t, v in SPEED_POINTS]


def simulator_parameters(actuation, seed, truth_log_file=''):
    """The simulator's parameters of one run (besides the plant and the soil at start)."""
    return {'load_start_time_s': LOAD_TIME_S, 'truth_log_file': truth_log_file,
            'noise_seed': int(seed), 'actuation': actuation,
            'speed_scenario': 'profile', 'speed_profile': speed_profile(),
            'terrain_sequence': [f'{t:g}:{soil}' for t, soil in TERRAIN]}


def _scenario_values():
    values = {p.name: p.default for p in SCHEMA}
    values.update(simulator_parameters('none', 0), load_scenario='step')
    return values


def speed_mps(t):
    """The drive's speed at times t (s), as the simulator computes it."""
    return np.asarray(build_speed(_scenario_values())(np.asarray(t, dtype=float)))


def load_n(t):
    """The wheel load at times t (s), as the simulator computes it."""
    return np.asarray(build_load(_scenario_values())(np.asarray(t, dtype=float)))


def planner_model():
    """The planner's default mobility model (its flexing loss and limits)."""
    return planner_schema.build_model({p.name: p.default for p in planner_schema.SCHEMA})


def read_truth_log(path):
    """(stamps s, Zs m, Zw - Zs m, pressure kPa, in contact 0/1) of a simulator truth log
    (``truth_log_file``, one row per plant step)."""
    data = np.genfromtxt(path, delimiter=',', names=True, ndmin=1)
    return (data['time_s'], data['soil_m'], data['wheel_m'] - data['soil_m'],
            data['pressure_pa'] * 1e-3, data['in_contact'])


def soil_at(t, library=None):
    """(k N/m^(n+2) for the tyre's width, n) of the soil under the wheel at times t (s)."""
    library = library or load_profiles()
    b = TYRES['feda'].width_m
    t = np.asarray(t, dtype=float)
    soils = [library[ROAD_SOIL]] + [library[name] for _, name in TERRAIN]
    index = np.searchsorted([time for time, _ in TERRAIN], t, side='right')
    k = np.array([s.modulus(b) for s in soils])[index]
    n = np.array([s.n for s in soils])[index]
    return k, n


def resistance(t, sinkage_m, deflection_m, pressure_kpa, model=None):
    """Per truth sample: compaction, flexing and total resistance (N), mean ground pressure
    (kPa) and load (N); ``core.mobility``'s formulas on the true state (module docstring)."""
    model = model or planner_model()
    tyre = TYRES['feda']
    k, n = soil_at(t)
    z = np.clip(np.asarray(sinkage_m, dtype=float), 0.0, None)
    force = load_n(t)
    compaction = tyre.width_m * k * z ** (n + 1.0) / (n + 1.0)
    flexing = model.flexing.force_n(np.asarray(pressure_kpa, dtype=float), force)
    area = tyre.width_m * contact_length(tyre.radius_m, np.asarray(deflection_m))
    with np.errstate(divide='ignore', invalid='ignore'):
        ground = np.where(area > 0.0, force / area * 1e-3, 0.0)
    return {'compaction_n': compaction, 'flexing_n': flexing,
            'resistance_n': compaction + flexing, 'ground_pressure_kpa': ground,
            'load_n': force}


def speed_minimum_kpa(t, model=None):
    """p_min(v(t), F(t)) of the planner's speed table at the drive's true speed (kPa; 0
    before the load step)."""
    model = model or planner_model()
    table = model.limits.speed_table
    v_kmh = speed_mps(t) * 3.6
    limits = np.array([p.max_speed_kmh for p in table.presets])
    pressures = np.array([p.pressure_kpa for p in table.presets])
    index = np.minimum(np.searchsorted(limits, v_kmh, side='left'), len(limits) - 1)
    force = load_n(t)
    scale = np.where(force > 0.0, (np.maximum(force, 1e-9) / table.rating.load_ref_n)
                     ** (1.0 / table.rating.exponent), 0.0)
    return pressures[index] * scale


def coverage(stamps_s, step_s=PLANT_STEP_S):
    """Samples received against the plant steps they should cover, from the first to the
    last stamp (every step is one sample at plant rate): {'samples', 'expected', 'missing',
    'gaps': [[time s of the last sample before a gap, steps missing], ...]}."""
    stamps = np.asarray(stamps_s, dtype=float)
    if stamps.size == 0:
        return {'samples': 0, 'expected': 0, 'missing': 0, 'gaps': []}
    steps = np.unique(np.round(stamps / step_s).astype(np.int64))
    expected = int(steps[-1] - steps[0]) + 1
    jumps = np.nonzero(np.diff(steps) > 1)[0]
    gaps = [[float(steps[i] * step_s), int(steps[i + 1] - steps[i] - 1)] for i in jumps]
    return {'samples': int(stamps.size), 'expected': expected,
            'missing': expected - int(steps.size), 'gaps': gaps}


def events():
    """{name: time s} of the events whose peaks the analysis takes: the load step and each
    terrain change."""
    out = {'load step': LOAD_TIME_S}
    out.update({f'{soil} at {t:g} s': t for t, soil in TERRAIN})
    return out


def suspect_peaks(gaps):
    """The events (:func:`events`) whose peak window (:data:`PEAK_WINDOW_S` after them)
    holds a gap of :func:`coverage`'s ``gaps``: peaks there may be missed."""
    return [name for name, start in events().items()
            if any(start - PLANT_STEP_S <= end < start + PEAK_WINDOW_S for end, _ in gaps)]


def settling_time(t, y, start_s, final, band=SETTLING_BAND):
    """Time after ``start_s`` from which |y - final| <= band |final| for good (s; inf if the
    last sample is outside the band, 0 if it never leaves it)."""
    outside = np.nonzero(np.abs(y - final) > band * abs(final))[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == y.size - 1:
        return math.inf
    return float(t[outside[-1] + 1] - start_s)


def _integrals(t, sel, r, v, below, over):
    dt = np.diff(t, append=t[-1] + PLANT_STEP_S) if t.size else t
    dt = np.minimum(dt, 10 * PLANT_STEP_S)            # a gap in the log is not integrated
    work = float(np.sum((r * v * dt)[sel]))
    distance = float(np.sum((v * dt)[sel]))
    return {'energy_kj': work * 1e-3, 'distance_km': distance * 1e-3,
            'energy_kj_per_km': work / distance if distance > 0 else math.nan,
            'below_speed_minimum_s': float(np.sum((dt * below)[sel])),
            'over_max_deflection_s': float(np.sum((dt * over)[sel]))}


def _mean(values):
    return float(values.mean()) if values.size else math.nan


def _max(values):
    return float(values.max()) if values.size else math.nan


def segment_numbers(t, sinkage_m, deflection_m, pressure_kpa, model=None):
    """{'segments': {key: numbers}, 'drive': numbers} of one run from its truth samples at
    the plant rate (:data:`QUANTITIES`, :data:`DRIVE_QUANTITIES`)."""
    model = model or planner_model()
    t = np.asarray(t, dtype=float)
    sink, defl = np.asarray(sinkage_m, dtype=float), np.asarray(deflection_m, dtype=float)
    press = np.asarray(pressure_kpa, dtype=float)
    r = resistance(t, sink, defl, press, model)
    v = speed_mps(t)
    loaded = t >= LOAD_TIME_S
    drive = loaded & (t < DURATION_S)       # the simulator runs on until it is stopped
    below = loaded & (press < speed_minimum_kpa(t, model) - PRESSURE_TOLERANCE_KPA)
    over = loaded & (defl > model.limits.max_deflection_m + DEFLECTION_TOLERANCE_M)
    out = {'segments': {}}
    for key, (_, a, b) in SEGMENTS.items():
        sel = (t >= a) & (t < b)
        tail = (t >= b - TAIL_S) & (t < b)
        numbers = _integrals(t, sel, r['resistance_n'], v, below, over)
        numbers.update({
            'steady_resistance_n': _mean(r['resistance_n'][tail]),
            'steady_compaction_n': _mean(r['compaction_n'][tail]),
            'steady_flexing_n': _mean(r['flexing_n'][tail]),
            'steady_sinkage_mm': _mean(sink[tail]) * 1e3,
            'peak_sinkage_mm': _max(sink[sel]) * 1e3,
            'steady_deflection_mm': _mean(defl[tail]) * 1e3,
            'peak_deflection_mm': _max(defl[sel]) * 1e3,
            'steady_pressure_kpa': _mean(press[tail]),
            'steady_ground_pressure_kpa': _mean(r['ground_pressure_kpa'][tail]),
            'steady_speed_kmh': _mean(v[tail]) * 3.6})
        out['segments'][key] = numbers
    out['drive'] = _integrals(t, drive, r['resistance_n'], v, below, over)
    return out


def true_optimum(key, model=None):
    """``core.mobility.optimise`` with the true soil, load and speed at the end of a segment,
    at the planner's decision speed (speed + its default ``speed_margin_kmh``): what the
    planner would command there with a perfect soil estimate. Returns (kPa, binding)."""
    from ..core.mobility import optimise
    model = model or planner_model()
    end = SEGMENTS[key][2] - PLANT_STEP_S
    margin = next(p.default for p in planner_schema.SCHEMA if p.name == 'speed_margin_kmh')
    speed = min(float(speed_mps(end)) * 3.6 + margin, model.limits.speed_table.max_speed_kmh)
    library = load_profiles()
    index = int(np.searchsorted([time for time, _ in TERRAIN], end, side='right'))
    soil = library[([ROAD_SOIL] + [name for _, name in TERRAIN])[index]]
    decision = optimise(soil, LOAD_N, speed, None, model)
    return decision.optimal_pressure_kpa, decision.binding_constraint


def compare(numbers):
    """The three runs side by side: {'segments': {key: {quantity: {run: value}}}, 'drive':
    {quantity: {run: value}}, 'verdicts': {key or 'drive': verdict}} with the planner
    against the paper's law (:func:`verdict`)."""
    runs = list(numbers)
    out = {'segments': {}, 'drive': {}, 'verdicts': {}, 'true_optimum': {}}
    for key in SEGMENTS:
        p_opt, binding = true_optimum(key)
        out['true_optimum'][key] = {'pressure_kpa': p_opt, 'binding': binding}
        out['segments'][key] = {q: {run: numbers[run]['segments'][key][q] for run in runs}
                                for q, _, _ in QUANTITIES}
        out['verdicts'][key] = verdict(numbers['paper']['segments'][key],
                                       numbers['optimal']['segments'][key])
    out['drive'] = {q: {run: numbers[run]['drive'][q] for run in runs}
                    for q, _, _ in DRIVE_QUANTITIES}
    out['verdicts']['drive'] = verdict(numbers['paper']['drive'], numbers['optimal']['drive'])
    return out


def verdict(paper, optimal):
    """'agree' (energies within :data:`AGREE`), 'planner' (the planner's is lower) or
    'paper' (the paper law's is lower), with the planner's change in % and the seconds each
    spent outside the limits."""
    e_paper, e_opt = paper['energy_kj_per_km'], optimal['energy_kj_per_km']
    change = (e_opt - e_paper) / e_paper
    winner = 'agree' if abs(change) < AGREE else ('planner' if change < 0 else 'paper')
    return {'winner': winner, 'planner_change_pct': change * 100,
            'paper_outside_limits_s': paper['below_speed_minimum_s']
            + paper['over_max_deflection_s'],
            'planner_outside_limits_s': optimal['below_speed_minimum_s']
            + optimal['over_max_deflection_s']}


def table(comparison):
    """The printed table of :func:`compare`."""
    runs = list(TITLES)
    head = f'{"":42s}' + ''.join(f'{TITLES[r]:>11s}' for r in runs) + f'{"planner":>11s}'
    lines = ['', head, f'{"":42s}' + ' ' * 11 * len(runs) + f'{"vs paper":>11s}']

    def row(label, values, digits):
        cells = ''.join(f'{values[r]:11.{digits}f}' for r in runs)
        p, o = values['paper'], values['optimal']
        relative = not label.strip().startswith('time ') and math.isfinite(p) and abs(p) > 1e-9
        change = f'{(o - p) / p * 100:10.1f}%' if relative else f'{"":>11s}'
        return f'{label:42s}{cells}{change}'
    for key, (title, a, b) in SEGMENTS.items():
        lines.append(f'{title} ({a:g}-{b:g} s)')
        for q, label, digits in QUANTITIES:
            lines.append(row('  ' + label, comparison['segments'][key][q], digits))
        best = comparison['true_optimum'][key]
        lines.append(f'  {"optimum with the true soil (kPa)":40s}{best["pressure_kpa"]:33.1f}'
                     f'  ({best["binding"]})')
    lines.append(f'whole drive ({LOAD_TIME_S:g}-{DURATION_S:g} s)')
    for q, label, digits in DRIVE_QUANTITIES:
        lines.append(row('  ' + label, comparison['drive'][q], digits))
    lines.append('(one run per column; energy = integral of R v dt over the distance, '
                 f'1 N = 1 kJ/km; steady = mean of the last {TAIL_S:g} s; runs agree within '
                 f'{AGREE:.0%} of energy)')
    return '\n'.join(lines)


#: The README's block of generated numbers (doc/readme_figure.py writes it from a run).
README_BEGIN = '<!-- demo-numbers: generated by make readme-figure from the run -->'
README_END = '<!-- /demo-numbers -->'


def _outside_text(seg, run):
    """'6.8 s below p_min(v), 0.7 s beyond the deflection limit' (times >= MENTION_S)."""
    parts = []
    if seg['below_speed_minimum_s'][run] >= MENTION_S:
        parts.append(f'{seg["below_speed_minimum_s"][run]:.1f} s below p_min(v)')
    if seg['over_max_deflection_s'][run] >= MENTION_S:
        parts.append(f'{seg["over_max_deflection_s"][run]:.1f} s beyond the deflection limit')
    return ', '.join(parts)


def _segment_sentence(key, seg, verdict_, best):
    title = SEGMENTS[key][0]
    p, o = (f'{seg["steady_pressure_kpa"][run]:.0f}' for run in ('paper', 'optimal'))
    e = {run: seg['energy_kj_per_km'][run] for run in RUNS}
    binding = best['binding'].replace('_', ' ')
    winner = {'agree': 'they agree', 'planner': 'the planner beats the paper law',
              'paper': 'the paper law costs less'}[verdict_['winner']]
    text = (f'**{title}**: {winner}, energy {e["paper"]:.0f} / {e["optimal"]:.0f} / '
            f'{e["passive"]:.0f} kJ/km (planner {verdict_["planner_change_pct"]:+.1f} %); '
            f'at the end {p} / {o} / {seg["steady_pressure_kpa"]["passive"]:.0f} kPa, the '
            f'optimum with the true soil {best["pressure_kpa"]:.0f} kPa '
            f'({"interior" if binding == "none" else binding})')
    outside = [f'{name}: {_outside_text(seg, run)}' for run, name in
               (('paper', 'paper law'), ('optimal', 'planner')) if _outside_text(seg, run)]
    return text + ('; outside the limits, ' + '; '.join(outside) if outside else '') + '.'


def readme_numbers(summary):
    """The README's paragraph of numbers, from a demo summary (``summary.json``)."""
    c = summary['comparison']
    missing = sum(run['truth_coverage']['missing'] for run in summary['runs'].values())
    drive = c['drive']
    verdict_ = c['verdicts']['drive']
    parts = [f'Paper law / planner / passive, one run each, from the ground truth at the plant '
             f'rate ({summary["truth_rate_hz"]:.0f} Hz, {missing} plant steps missing); energy '
             f'is the motion resistance integrated over the distance (1 N = 1 kJ/km), "at the '
             f'end" the mean of a segment\'s last {TAIL_S:g} s; two runs agree within '
             f'{AGREE:.0%} of energy.']
    groups = {winner: [f'{SEGMENTS[key][0]} ({c["verdicts"][key]["planner_change_pct"]:+.1f} %)'
                       for key in SEGMENTS if c['verdicts'][key]['winner'] == winner]
              for winner in ('planner', 'agree', 'paper')}
    verdict_ = c['verdicts']['drive']
    parts.append(
        f'**The planner beats the paper law** on energy (by {AGREE:.0%} or more): '
        f'{"; ".join(groups["planner"]) or "in no segment"}. **They agree**: '
        f'{"; ".join(groups["agree"]) or "in no segment"}. **The paper law costs less**: '
        f'{"; ".join(groups["paper"]) or "in no segment"}. Outside the limits (time below '
        f'p_min(v) or beyond the deflection limit): paper law '
        f'{verdict_["paper_outside_limits_s"]:.1f} s, planner '
        f'{verdict_["planner_outside_limits_s"]:.1f} s.')
    parts += [_segment_sentence(key, c['segments'][key], c['verdicts'][key],
                                c['true_optimum'][key]) for key in SEGMENTS]
    sand = c['segments']['sand_slow']['steady_sinkage_mm']
    outside = {run: drive['below_speed_minimum_s'][run] + drive['over_max_deflection_s'][run]
               for run in RUNS}
    verdict_ = c['verdicts']['drive']
    parts.append(f'**Whole drive**: {drive["energy_kj_per_km"]["paper"]:.0f} / '
                 f'{drive["energy_kj_per_km"]["optimal"]:.0f} / '
                 f'{drive["energy_kj_per_km"]["passive"]:.0f} kJ/km (planner '
                 f'{verdict_["planner_change_pct"]:+.1f} %); outside the limits '
                 + ' / '.join(f'{outside[run]:.1f}' for run in ('paper', 'optimal', 'passive'))
                 + f' s; sinkage at the end of the sand {sand["paper"]:.1f} / '
                 f'{sand["optimal"]:.1f} / {sand["passive"]:.1f} mm.')
    return parts


def readme_block(summary):
    """The README's generated block: markers around :func:`readme_numbers`, one wrapped
    list item per paragraph."""
    first, verdicts, *items = readme_numbers(summary)
    body = [textwrap.fill(first, width=95, break_on_hyphens=False), '',
            textwrap.fill(verdicts, width=95, break_on_hyphens=False), '']
    body += [textwrap.fill(item, width=95, initial_indent='- ', subsequent_indent='  ',
                           break_on_hyphens=False) for item in items]
    return f'{README_BEGIN}\n' + '\n'.join(body) + f'\n{README_END}'


def replace_readme_block(text, summary):
    """``text`` (the README) with its generated block replaced by :func:`readme_block`."""
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f'README: the markers {README_BEGIN!r} ... {README_END!r} are missing')
    head, rest = text.split(README_BEGIN, 1)
    tail = rest.split(README_END, 1)[1]
    return head + readme_block(summary) + tail
