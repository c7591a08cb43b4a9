"""The soak benchmark's quick mode, and faults under load: kill -9 and SIGSTOP of nodes beside two CPU hogs."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

# Out of `make test` for their minutes (make soak-test runs them): beside their hogs each takes 1 to 5 minutes on
# a loaded machine. tests/test_distributed.py checks the port clean-up after a kill -9 in `make test`.
pytestmark = pytest.mark.soak

REPO = Path(__file__).resolve().parents[1]
SOAK = importlib.util.spec_from_file_location('soak', REPO / 'benchmarks' / 'soak.py')
soak = importlib.util.module_from_spec(SOAK)
SOAK.loader.exec_module(soak)


def test_the_quick_soak_runs_whole_or_explained_and_leaves_nothing(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO / 'benchmarks' / 'soak.py'), '--quick', '--out', str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = list(csv.DictReader(open(tmp_path / 'runs.csv')))
    assert [r['kind'] for r in rows] == ['short', 'short', 'long']
    for r in rows:
        assert r['outcome'] in ('whole', 'degraded') and r['held'] == 'yes', r
        assert (r['outcome'] == 'whole') == (r['equals_sim'] == 'yes'), r
        assert r['leftover_procs'] == r['leftover_ports'] == r['leftover_shm'] == r['reader_shm'] == '0', r
        assert r['outcome'] == 'whole' or r['why'], r
    assert rows[-1]['bag_report'] in ('whole', 'partial')
    samples = list(csv.DictReader(open(tmp_path / 'long.csv')))
    assert samples and {'mtd_world', 'mtd_evaluator', 'mtd_agent_0'} <= set(samples[0])
    assert max(int(s['step']) for s in samples) > 30
    assert (tmp_path / 'soak.png').stat().st_size > 10_000
    assert 'long: RSS MiB from step' in (tmp_path / 'summary.txt').read_text()


@pytest.fixture
def two_hogs():
    hogs = soak.start_hogs(2)
    yield
    for hog in hogs:
        hog.kill()
        hog.wait()


@pytest.mark.parametrize('fault', soak.FAULTS)
def test_a_fault_under_load_is_degraded_or_failed_never_normal_and_its_bag_reads(fault, two_hogs, tmp_path):
    """kill -9 of agent 2, the world or the evaluator, or SIGSTOP of agent 2, 60 measured steps in, beside 2 hogs."""
    spec = {'run': 0, 'kind': fault, 'algorithm': 'random', 'case': 'known', 'seed': 7, 'steps': 250, 'warmup': 30}
    row = soak.launch(spec, tmp_path, 180, fault=fault)
    assert isinstance(row['fault_step'], int) and row['fault_step'] >= 30 + soak.FAULT_AFTER, row
    assert row['exit'] == (3 if 'agent' in fault else 1), row
    if 'agent' in fault:
        assert 'sensor 2 lost from step' in row['why'], row
    else:
        assert row['one_line'] and fault.split('-')[1] in row['why'], row
    assert row['bag_report'] in ('whole', 'partial', 'empty'), row
    assert row['leftover_procs'] == row['leftover_ports'] == row['leftover_shm'] == 0, (row['shm_left'], row)
    assert row['held'] == 'yes', row
