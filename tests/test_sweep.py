"""`mtd experiments --set`: model-choice sweeps, their overrides and their validation."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from mtd_core.scenario import ScenarioError, load_scenario, with_overrides


def mtd(*args):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args],
                          capture_output=True, text=True, timeout=600)


def test_overrides_replace_one_field_and_keep_the_rest():
    standard = load_scenario('standard')
    wider = with_overrides(standard, {'fov.half_width': 75})
    assert (wider.fov.shape, wider.fov.reach) == ('square', 75.0) and wider.name == 'standard'
    np.testing.assert_array_equal(wider.obstacles, standard.obstacles)
    assert (wider.sensors, wider.sensor_speed) == (standard.sensors, standard.sensor_speed)
    more = with_overrides(standard, {'obstacles.count': 8})
    np.testing.assert_array_equal(more.obstacles[:5], standard.obstacles)    # same obstacle seed
    assert len(more.obstacles) == 8
    tuned = with_overrides(standard, {'algorithms.sj.margin': 0.0})
    assert tuned.algorithms == {'sj': {'margin': 0.0}}
    assert with_overrides(standard, {}) is standard


@pytest.mark.parametrize('overrides, words', [
    ({'bogus': 1}, "unknown field 'bogus'"),
    ({'fov.half_width': 'wide'}, "field 'fov.half_width': must be a number"),
    ({'fov': 60}, "field 'fov': must name its size"),
    ({'algorithms.sj.nope': 1}, 'unknown parameter'),
    ({'area.side': 3}, 'area is not a mapping'),
    ({'obstacles.count': -1}, 'must be non-negative'),
    ({'sources': ['north']}, 'must be one of top, left, bottom, right'),
])
def test_a_bad_override_is_a_scenario_error_naming_it(overrides, words):
    with pytest.raises(ScenarioError, match=words) as err:
        with_overrides(load_scenario('standard'), overrides)
    assert '\n' not in str(err.value)


@pytest.mark.parametrize('bad', [['--set', 'bogus=1'], ['--set', 'fov.half_width=x,60'], ['--set', 'fov'], ['--set', '=3'],
                                 ['--set', 'algorithms.sj.nope=1'], ['--set', 'fov.radius=60', '--set', 'fov.radius=75'],
                                 ['--set', 'sensor_speed=3,'], ['--set', 'fov={a: [1}']])
def test_bad_sets_exit_2_with_one_line_and_write_nothing(bad, tmp_path):
    proc = mtd('experiments', '--out', str(tmp_path / 'out'), '--runs', '1', '--steps', '10', *bad)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('mtd experiments: error: '), proc.stderr
    assert not (tmp_path / 'out').exists()


def read_rows(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def test_a_sweep_runs_every_point_on_the_same_seeds_and_resumes(tmp_path):
    common = ['--configs', 'standard', '--cases', 'known', '--algorithms', 'parker', '--runs', '2',
              '--steps', '60', '--warmup', '100', '--jobs', '1']
    plain = mtd('experiments', '--out', str(tmp_path / 'plain'), *common, '--ceiling')
    assert plain.returncode == 0, plain.stderr
    static, mobile = read_rows(tmp_path / 'plain' / 'ceiling.csv')      # two reference rows per table
    assert [(r['config'], r['case'], r['ceiling']) for r in (static, mobile)] == [
        ('standard', 'known', 'static'), ('standard', 'known', 'mobile')]
    assert 0 < float(static['k1']) <= 1 and 0 < float(mobile['k1']) <= 1
    table = (tmp_path / 'plain' / 'table2.md').read_text()
    assert '*static ceiling* (K)' in table and '*mobile ceiling* (K)' in table and 'static → mobile' in table
    swept = mtd('experiments', '--out', str(tmp_path / 'sweep'), *common, '--set', 'sensor_speed=3,4.5')
    assert swept.returncode == 0, swept.stderr
    rows = read_rows(tmp_path / 'sweep' / 'table2.csv')
    assert [r['sensor_speed'] for r in rows] == ['3', '4.5']
    base, reference = read_rows(tmp_path / 'plain' / 'table2.csv')
    assert (base['algorithm'], reference['algorithm']) == ('parker', 'mobile_ceiling')
    assert reference['k0'] == mobile['k0'] and reference['static_to_mobile'] == ''
    low, high = 1 - float(static['k0']), 1 - float(mobile['k0'])
    assert abs(float(base['static_to_mobile']) - (1 - float(base['k0']) - low) / (high - low)) < 1e-5
    # The point that equals the bundled value is the plain grid's cell, digit for digit.
    assert [rows[0][k] for k in ('k0', 'k1', 'k2', 'k1_ci95')] == [base[k] for k in ('k0', 'k1', 'k2', 'k1_ci95')]
    assert rows[1]['k1'] != rows[0]['k1']
    assert (tmp_path / 'sweep' / 'sweep.png').stat().st_size > 10_000
    runs = [json.loads(line) for line in (tmp_path / 'sweep' / 'runs.jsonl').read_text().splitlines()]
    assert sorted(r['set']['sensor_speed'] for r in runs) == [3, 3, 4.5, 4.5]

    again = mtd('experiments', '--out', str(tmp_path / 'sweep'), *common, '--set', 'sensor_speed=3,4.5')
    assert again.returncode == 0 and '(4 already in' in again.stderr, again.stderr
    assert read_rows(tmp_path / 'sweep' / 'table2.csv') == rows
    other = mtd('experiments', '--out', str(tmp_path / 'sweep'), *common, '--set', 'sensor_speed=5')
    assert other.returncode == 2 and 'holds a grid made with other settings' in other.stderr


def row(algorithm, case, k1, ci, **extra):
    return {'algorithm': algorithm, 'case': case, 'k1': k1, 'k1_ci95': ci, 'config': 'standard', 'set': {}, **extra}


def test_a_claim_holds_only_when_the_intervals_are_apart():
    from mtd_bringup.comparison import claim_verdicts
    rows = [row('krishna', 'known', 0.50, 0.02), row('parker', 'known', 0.30, 0.02), row('sj', 'known', 0.40, 0.02),
            row('krishna', 'unknown', 0.20, 0.01), row('parker', 'unknown', 0.45, 0.02), row('sj', 'unknown', 0.60, 0.03)]
    verdicts = {words: result for words, result, _ in claim_verdicts(rows)}
    assert verdicts == {'known: Krishna best': 'holds', 'unknown: SJ best': 'holds', 'unknown: Parker > Krishna': 'holds'}
    rows[2]['k1'] = 0.49                                    # SJ(K) within the intervals of Krishna(K)
    rows[4]['k1'] = 0.10                                    # Parker(U) clearly below Krishna(U)
    verdicts = {words: result for words, result, _ in claim_verdicts(rows)}
    assert verdicts['known: Krishna best'] == 'overlap'
    assert verdicts['unknown: Parker > Krishna'] == 'fails'


def test_the_paper_table_is_read_and_compared_number_for_number(tmp_path):
    from mtd_bringup.comparison import paper_comparison, read_paper_table
    path = tmp_path / 'paper.csv'
    path.write_text('# a note\nalgorithm,case,k0,k1,k2,k3\nkrishna,known,0.46,0.51,0.03,0.01\n')
    paper = read_paper_table(path)
    assert paper == {('krishna', 'known'): [0.46, 0.51, 0.03, 0.01]}
    ours = row('krishna', 'known', 0.41, 0.02, k0=0.56, k2=0.03, k3=0.0, k4plus=0.0, ci95=[0.02, 0.02, 0.01, 0.0])
    table, mae, n = paper_comparison([ours], paper)
    assert n == 4 and mae == pytest.approx((0.10 + 0.10 + 0.0 + 0.01) / 4)
    assert '| krishna (K) | 0.560 ± 0.020 | 0.46 | +0.100 |' in table
    path.write_text('algorithm,case,k0,k1\nkrishna,known,x,1\n')
    with pytest.raises(ValueError, match='row 1 is not'):
        read_paper_table(path)
    with pytest.raises(ValueError, match='cannot read'):
        read_paper_table(tmp_path / 'missing.csv')


def test_a_bad_paper_file_exits_2_with_one_line(tmp_path):
    proc = mtd('experiments', '--out', str(tmp_path / 'out'), '--paper', str(tmp_path / 'none.csv'))
    assert proc.returncode == 2 and proc.stderr.startswith('mtd experiments: error: --paper '), proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_set_warmup_takes_the_place_of_the_warmup_flag(tmp_path):
    proc = mtd('experiments', '--out', str(tmp_path / 'w'), '--configs', 'standard', '--cases', 'known',
               '--algorithms', 'stationary', '--runs', '1', '--steps', '30', '--warmup', '600', '--jobs', '1',
               '--set', 'warmup=0,400')
    assert proc.returncode == 0, proc.stderr
    runs = {r['set']['warmup']: r for r in map(json.loads, (tmp_path / 'w' / 'runs.jsonl').read_text().splitlines())}
    assert runs[0]['empty_steps'] > 0            # an empty area at first: the flag's 600 was not used
    assert runs[400]['empty_steps'] == 0


def test_a_grid_with_no_target_in_the_area_is_one_line_and_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'experiments', '--configs', 'standard', '--runs', '1',
                           '--steps', '10', '--warmup', '0', '--jobs', '1', '--out', str(tmp_path / 'grid')],
                          capture_output=True, text=True, timeout=300)
    errors = [line for line in proc.stderr.splitlines() if 'error' in line]
    assert proc.returncode == 2 and len(errors) == 1 and 'no run of some cell had a target' in errors[0], proc.stderr
    assert 'Traceback' not in proc.stderr
