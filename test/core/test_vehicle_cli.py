"""``tyre-soil vehicle`` (tools/vehicle_cli.py): the three modes' figures as JSON and text,
the CSV of every step, and bad files reported on one line with exit status 2."""

import csv
import json

import pytest
from repo_paths import repo_path

from tyre_soil_ros import cli

V6 = repo_path('config', 'vehicles', 'feda_6x6.yaml')


def test_json_has_the_figures(capsys, tmp_path):
    out_csv = tmp_path / 'steps.csv'
    assert cli.main(['vehicle', '--dt', '1.0', '--json', '--csv', str(out_csv)]) == 0
    out = json.loads(capsys.readouterr().out)
    modes = out['modes']
    assert set(modes) == {'passive', 'adaptive', 'preview'}
    assert out['vehicle'] == 'feda_4x4' and out['route'] == 'demo_route'
    # Adaptive costs less than passive on the demo route (soft sand in the middle).
    assert modes['adaptive']['energy_kj_per_km'] < modes['passive']['energy_kj_per_km']
    assert out['saving_adaptive_vs_passive'] == pytest.approx(
        1 - modes['adaptive']['energy_kj_per_km'] / modes['passive']['energy_kj_per_km'])
    assert out['preview_gain']['rear_axle'] == 'rear'
    assert out['preview_gain']['energy_kj'] >= -1e-6
    assert out['vehicle_description']['namespaces']['rl'] == '/wheel_rl'
    with open(out_csv, encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    assert {r['mode'] for r in rows} == {'passive', 'adaptive', 'preview'}
    assert {'rl_pressure_kpa', 'rl_soil', 'reserve_kpa'} <= set(rows[0])


def test_text_names_the_modes_and_the_gain(capsys):
    assert cli.main(['vehicle', '--vehicle', V6, '--payload', '10000', '--dt', '2.0']) == 0
    text = capsys.readouterr().out
    assert 'vehicle feda_6x6: 6 wheels on 3 axles, per_wheel CTIS' in text
    assert 'preview gain on the rear axle' in text
    for mode in ('passive', 'adaptive', 'preview'):
        assert f'\n{mode}' in text


def test_bad_files_give_one_line_and_status_2(capsys, tmp_path):
    bad = tmp_path / 'route.yaml'
    bad.write_text(open(repo_path('config', 'routes', 'demo_route.yaml')).read()
                   .replace('paper_dense_sand', 'moon_dust'))
    assert cli.main(['vehicle', '--route', str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert f"{bad}: segments[2]: key 'soil': unknown soil profile 'moon_dust'" in err
    assert cli.main(['vehicle', '--vehicle', str(tmp_path / 'none.yaml')]) == 2
    assert 'cannot read vehicle file' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(['vehicle', '--dt', '-1'])
