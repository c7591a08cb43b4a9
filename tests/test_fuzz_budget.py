"""The `make fuzz` plugin (tests/fuzz_budget.py): a spent budget cuts a property short, never to no example at all."""

import os
import subprocess
import sys
from pathlib import Path

from fuzz_budget import MIN_RUN

PROPERTY = '''
from hypothesis import given, settings, strategies as st

@settings(max_examples=400, database=None)
@given(st.integers())
def test_a_property(n):
    assert isinstance(n, int)
'''


def test_a_property_whose_share_is_spent_still_runs_its_minimum_and_says_it_was_cut(tmp_path):
    (tmp_path / 'test_prop.py').write_text(PROPERTY)
    env = dict(os.environ, MTD_FUZZ_BUDGET='0', PYTHONPATH=str(Path(__file__).parent))
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'fuzz_budget', '-p', 'no:cacheprovider',
                           str(tmp_path / 'test_prop.py')], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    row = next(line for line in proc.stdout.splitlines() if line.startswith('test_a_property '))
    assert int(row.split()[1]) == MIN_RUN >= 10 and 'cut short' in row, row
