"""Every benchmark's quick mode runs through the entry point and prints its table with the ratio it exists for.

The figures of a quick run mean nothing (a few steps each); what is checked is that no benchmark rots: it
runs to its end, its table parses, and its ratio column holds numbers. The quick runs go in two lanes side by
side: the ones that launch DDS processes one after the other (two launches at once on a busy 2-core machine
starved an agent of its join), and the in-process ones beside them.
"""

import concurrent.futures
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import netns
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.__main__ import BENCHMARKS  # noqa: E402

NEEDS_ROOT = {'multihost'}
#: The quick runs that start DDS processes (launches, ping-pongs, replays): one at a time.
LAUNCHING = {'distributed', 'memory', 'cost', 'bag', 'foxglove', 'attack', 'multihost', 'soak', 'startup'}


def bench(*args, timeout=600):
    return subprocess.run([sys.executable, '-m', 'benchmarks', *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def test_the_entry_point_lists_every_benchmark_with_its_script():
    proc = bench()
    assert proc.returncode == 0, proc.stderr
    for b in BENCHMARKS:
        assert f'| {b.name} | benchmarks/{b.script} |' in proc.stdout
        assert (REPO / 'benchmarks' / b.script).is_file()


def test_docs_benchmarks_md_lists_the_benchmarks_the_entry_point_lists():
    assert bench().stdout.strip() in (REPO / 'docs' / 'benchmarks.md').read_text()


@pytest.mark.parametrize('args, says', [(['nonesuch'], "no benchmark 'nonesuch'"),
                                        (['engine', '--quick', '--runs', '3'], '--quick takes no arguments')])
def test_a_bad_benchmark_call_is_one_line_and_exit_2(args, says):
    proc = bench(*args)
    assert proc.returncode == 2 and says in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def root_ok():
    try:
        netns.skip_unless_root()
    except pytest.skip.Exception:
        return False
    return True


@pytest.fixture(scope='module')
def quick_runs(tmp_path_factory):
    """{name: (finished process, its --out folder)} of every quick run, in the two lanes."""
    names = [b.name for b in BENCHMARKS if b.name not in NEEDS_ROOT or root_ok()]
    outs = {name: tmp_path_factory.mktemp(name) for name in names}

    def lane(members):
        return {n: bench(n, '--quick', '--json', '--out', str(outs[n])) for n in members}
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        lanes = [pool.submit(lane, [n for n in names if (n in LAUNCHING) == launching]) for launching in (True, False)]
        procs = {**lanes[0].result(), **lanes[1].result()}
    return {name: (procs[name], outs[name]) for name in names}


@pytest.mark.parametrize('name', [b.name for b in BENCHMARKS])
def test_the_quick_run_of_each_benchmark_prints_its_table_and_ratio(name, quick_runs):
    if name in NEEDS_ROOT:
        netns.skip_unless_root()
    proc, tmp_path = quick_runs[name]
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    result = json.loads(proc.stdout)
    assert result['benchmark'] == name and result['quick'] and result['commit'] and result['date']
    assert result['tables'] and all(t['rows'] for t in result['tables']), result['tables']
    values = [float(v.split()[0]) for v in result['ratio']['values']]
    assert values and all(math.isfinite(v) and v >= 0 for v in values), result['ratio']
    assert json.loads((tmp_path / f'{name}.json').read_text()) == result
    assert result['ratio']['column'] in (tmp_path / f'{name}.md').read_text()


def test_the_soak_keeps_the_bag_and_logs_of_a_run_that_did_not_hold_and_removes_only_that_runs(tmp_path):
    """A soak run that failed once (2026-12-20) left nothing to read: its bag and logs went with the others."""
    spec = importlib.util.spec_from_file_location('soak', REPO / 'benchmarks' / 'soak.py')
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    work, kept = tmp_path / 'work', tmp_path / 'kept'
    (work / 'run1.logs').mkdir(parents=True)
    (work / 'run1.logs' / 'evaluator.log').write_text('joined after 0.7 s')
    (work / 'run1.mcap').write_bytes(b'bag')
    (work / 'run10.mcap').write_bytes(b'another run')
    soak.clear_run(work, 1, kept)
    assert sorted(p.name for p in (kept / 'run1').iterdir()) == ['run1.logs', 'run1.mcap']
    assert (kept / 'run1' / 'run1.logs' / 'evaluator.log').read_text() == 'joined after 0.7 s'
    assert [p.name for p in work.iterdir()] == ['run10.mcap']
    soak.clear_run(work, 10)
    assert list(work.iterdir()) == []
