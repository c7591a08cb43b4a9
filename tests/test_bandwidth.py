"""`mtd bandwidth`: agent-to-agent bytes against targets and sensors, and both engines agree."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from mtd_bringup import bandwidth
from mtd_core.packets import pointcloud2_cdr_size

STEPS = 300


def _rows(algorithm, rates=(0.0125, 0.1), sensors=(5,), sources=(2,), runs=2, steps=STEPS):
    points = [(algorithm, so, r, se) for se in sensors for so in sources for r in rates]
    return {(r['sources'], r['emission_rate'], r['sensors']): r
            for r in bandwidth.sweep(points, runs, steps, seed=1, case='known', jobs=1)}


def mtd(*args):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          timeout=300)


def test_derived_scenarios_change_only_lambda_and_sensors():
    s = bandwidth.make_scenario(4, 0.1, 3)
    base = bandwidth.make_scenario(2, 0.025, 5)
    assert s.n_sensors == 3 and s.sources == ('top', 'left', 'bottom', 'right') and s.emission_rate == 0.1
    assert s.sensors == base.sensors[:3]
    np.testing.assert_array_equal(s.obstacles, base.obstacles)
    assert bandwidth.make_scenario(2, 0.025, 7).n_sensors == 7


def test_sj_bytes_grow_with_the_targets():
    rows = _rows('sj')
    low, high = rows[(2, 0.0125, 5)], rows[(2, 0.1, 5)]
    assert high['mean_targets'] > 4 * low['mean_targets']
    assert high['a2a_bytes_per_step'] > low['a2a_bytes_per_step'] + 20
    # every extra byte is a 40-byte TARGET row on top of the 5 fixed-size SELF messages
    assert low['a2a_msgs_per_step'] == high['a2a_msgs_per_step'] == 5
    assert low['a2a_bytes_per_step'] >= 5 * pointcloud2_cdr_size(1)


@pytest.mark.parametrize('algorithm', ['krishna', 'parker'])
def test_implicit_cooperation_bytes_do_not_depend_on_the_targets(algorithm):
    rows = _rows(algorithm, rates=(0.0125, 0.05, 0.1), sources=(2, 4), steps=150, runs=1)
    targets = [r['mean_targets'] for r in rows.values()]
    assert max(targets) > 4 * min(targets)
    per_step = {r['a2a_bytes_per_step'] for r in rows.values()}
    assert len(per_step) == 1, per_step
    assert all(r['a2a_bytes_per_step_sd'] == 0 for r in rows.values())


def test_bytes_scale_with_the_sensors():
    for algorithm in ('parker', 'krishna'):
        rows = _rows(algorithm, rates=(0.05,), sensors=(3, 5, 7), steps=100, runs=1)
        per_sensor = {r['a2a_bytes_per_step'] / r['sensors'] for r in rows.values()}
        assert len(per_sensor) == 1, (algorithm, per_sensor)   # one fixed-size message per sensor and step
        assert [rows[(2, 0.05, n)]['a2a_msgs_per_step'] for n in (3, 5, 7)] == [3, 5, 7]
    sj = _rows('sj', rates=(0.05,), sensors=(3, 5, 7), steps=STEPS, runs=1)
    b = [sj[(2, 0.05, n)]['a2a_bytes_per_step'] for n in (3, 5, 7)]
    assert b[0] < b[1] < b[2]
    assert b[0] >= 3 * pointcloud2_cdr_size(1) and b[2] >= 7 * pointcloud2_cdr_size(1)


def test_the_command_writes_the_documented_csv_and_a_plot(tmp_path):
    proc = mtd('bandwidth', '--out', str(tmp_path), '--runs', '2', '--steps', '60', '--algorithms', 'parker', 'sj',
               '--rates', '0.025', '0.1', '--sensors', '3', '--sources', '2', '--jobs', '1')
    assert proc.returncode == 0, proc.stderr
    with open(tmp_path / 'bandwidth.csv', newline='') as f:
        reader = csv.reader(f)
        header = next(reader)
        body = list(reader)
    assert tuple(header) == bandwidth.CSV_COLUMNS
    for column in ('algorithm', 'sources', 'emission_rate', 'sensors', 'mean_targets', 'a2a_bytes_per_step',
                   'a2a_bytes_per_sim_s', 'a2a_msgs_per_step', 'engine'):
        assert column in header
    assert len(body) == 4
    rows = [dict(zip(header, line)) for line in body]
    assert {r['engine'] for r in rows} == {'in-process'}
    for r in rows:
        assert float(r['a2a_bytes_per_sim_s']) == pytest.approx(float(r['a2a_bytes_per_step']) * 10, rel=1e-5)
        assert r['sensors'] == '3' and r['runs'] == '2' and r['steps'] == '60'
    assert (tmp_path / 'bandwidth.png').stat().st_size > 10_000
    assert 'B/step' in proc.stdout and 'parker' in proc.stdout and 'sj' in proc.stdout


@pytest.mark.parametrize('bad', [['--rates', '0'], ['--rates', '1.5'], ['--rates', 'x'], ['--sensors', '0'],
                                 ['--sensors', '8'], ['--sources', '3'], ['--runs', '0'], ['--steps', '-1'],
                                 ['--algorithms', 'nope'], ['--case', 'both'], ['--bogus']])
def test_bad_arguments_exit_2_with_one_line(bad, tmp_path):
    proc = mtd('bandwidth', '--out', str(tmp_path / 'out'), *bad)
    assert proc.returncode == 2
    assert proc.stderr.startswith('mtd bandwidth: error: ')
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / 'out').exists()


def test_distributed_bytes_equal_the_in_process_bytes(tmp_path):
    """Real DDS, real processes (launch_run leases its own domain): the evaluator meters the same bytes."""
    scenario = bandwidth.make_scenario(2, 0.1, 5)
    steps = 150
    sim = bandwidth.inprocess_run(scenario, 'known', 'sj', 2, 0, steps)
    dist = bandwidth.distributed_run(scenario, 'known', 'sj', 2, 0, steps, tmp_path)
    np.testing.assert_array_equal(dist['counts'], sim['counts'])
    assert sim['bytes'] > steps * 5 * pointcloud2_cdr_size(1)      # some target rows were sent
    assert sim['messages'] == steps * 5
    per_msg = dist['bytes'] / max(dist['messages'], 1) - sim['bytes'] / sim['messages']
    assert (dist['messages'], dist['bytes']) == (sim['messages'], sim['bytes']), (
        f"the evaluator metered {dist['messages']} of {sim['messages']} messages, {dist['bytes']} B against "
        f"{sim['bytes']} B in-process ({per_msg:+.2f} B per message)")
    assert dist['bytes_per_step'] == pytest.approx(sim['bytes'] / steps, rel=1e-12)
    assert dist['dropped_messages'] == 0
    assert sorted(r['sender'] for r in dist['rows']) == list(range(5))
    row_in = bandwidth.point_row(('sj', 2, 0.1, 5), [sim], 'known', steps, bandwidth.IN_PROCESS)
    row_dist = bandwidth.point_row(('sj', 2, 0.1, 5), [dist], 'known', steps, bandwidth.DISTRIBUTED)
    for key in ('a2a_bytes_per_step', 'a2a_msgs_per_step', 'mean_targets', 'a2a_bytes_per_sim_s'):
        assert row_in[key] == row_dist[key]
