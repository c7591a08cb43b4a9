import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def mtd(*args):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args],
                          capture_output=True, text=True, timeout=300)


def test_same_seed_gives_byte_identical_output_and_another_seed_does_not():
    args = ['sim', '--scenario', 'standard', '--case', 'unknown', '--algorithm', 'random',
            '--runs', '2', '--steps', '300', '--warmup', '50']
    a = mtd(*args, '--seed', '7')
    b = mtd(*args, '--seed', '7')
    c = mtd(*args, '--seed', '8')
    assert a.returncode == 0, a.stderr
    assert a.stdout == b.stdout
    assert a.stdout != c.stdout


def test_json_has_the_documented_keys_and_fractions_sum_to_one():
    proc = mtd('sim', '--algorithm', 'random', '--runs', '3', '--steps', '200', '--warmup', '100', '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {'k', 'ci95', 'A', 'runs', 'steps'} <= set(out)
    assert len(out['k']) == 6 and out['runs'] == 3 and out['steps'] == 200
    assert sum(out['k']) == pytest.approx(1.0, abs=1e-5)


def test_table_output_lists_every_k():
    proc = mtd('sim', '--algorithm', 'stationary', '--runs', '1', '--steps', '100')
    assert proc.returncode == 0
    assert 'k   fraction' in proc.stdout
    assert proc.stdout.count('\n  ') >= 7


@pytest.mark.parametrize('bad', [['--runs', '0'], ['--steps', '-5'], ['--algorithm', 'nope'], ['--case', 'both']])
def test_bad_arguments_exit_2(bad):
    proc = mtd('sim', *bad)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr


def test_progress_off_a_terminal_prints_a_line_at_every_tenth_of_long_work():
    import io

    from mtd_bringup.progress import Progress
    stream = io.StringIO()
    with Progress(25, 'grid', stream=stream) as bar:
        for _ in range(25):
            bar.advance()
    lines = stream.getvalue().splitlines()
    assert [line.split(' after')[0] for line in lines] == [f'grid: {d}/25' for d in (3, 5, 8, 10, 13, 15, 18, 20, 23, 25)]
    short = io.StringIO()
    with Progress(5, 'sim', stream=short) as bar:
        for _ in range(5):
            bar.advance()
    assert short.getvalue() == ''


def test_work_inside_one_item_prints_a_line_once_a_heartbeat_passed_without_one(monkeypatch):
    import io

    from mtd_bringup import progress
    monkeypatch.setattr(progress, 'HEARTBEAT', 0.2)
    stream = io.StringIO()
    with progress.Progress(1, 'sim', stream=stream) as bar:
        started = time.monotonic()
        while time.monotonic() - started < 0.9:
            bar.working('warm-up step 5/10')
            time.sleep(0.01)
    lines = stream.getvalue().splitlines()
    assert 3 <= len(lines) <= 5, lines
    assert all(line.startswith('sim: 0/1, warm-up step 5/10, after ') for line in lines), lines
    quiet = io.StringIO()
    with progress.Progress(1, 'sim', stream=quiet, enabled=False) as bar:
        time.sleep(0.3)
        bar.working('step 1/2')
    assert quiet.getvalue() == ''


def test_one_run_says_its_interval_needs_two_runs_instead_of_printing_nan():
    args = ('sim', '--algorithm', 'random', '--steps', '200', '--warmup', '100')
    one = mtd(*args, '--runs', '1')
    assert one.returncode == 0, one.stderr
    assert 'nan' not in one.stdout.lower() and 'the 95% interval needs two runs' in one.stdout
    assert '1 run x 200 steps' in one.stdout
    two = mtd(*args, '--runs', '2')
    assert 'needs two runs' not in two.stdout and '±0.' in two.stdout
    out = json.loads(mtd(*args, '--runs', '1', '--json').stdout)
    assert out['runs'] == 1 and out['ci95'] == [None] * len(out['k']) and out['A_ci95'] is None


def test_a_one_run_grid_makes_no_claim_and_prints_no_nan(tmp_path):
    proc = mtd('experiments', '--runs', '1', '--steps', '30', '--warmup', '10', '--configs', 'standard',
               '--jobs', '1', '--out', str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    table = (tmp_path / 'table2.md').read_text()
    assert 'nan' not in table.lower() and 'the 95% interval needs two runs' in table
    assert proc.stdout.count('cannot tell (the 95% interval needs two runs)') == 3


def test_a_ctrl_c_while_mtd_loads_its_modules_is_one_line_and_exit_130():
    """The console script, hit once shapely's GEOS is loaded, amid mtd's imports (a second or more): no traceback."""
    proc = subprocess.Popen([str(Path(sys.executable).with_name('mtd')), 'sim', '--runs', '1'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    maps = Path(f'/proc/{proc.pid}/maps')
    deadline = time.monotonic() + 60
    while 'libgeos' not in maps.read_text() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, 'mtd ended before it had loaded shapely'
    os.kill(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.count('\n') == 1 and stderr.rstrip().endswith('interrupted'), stderr
