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


@settings(max_examples=400, database=None)
@given(st.data())
def test_a_property_that_draws_in_its_body(data):
    assert isinstance(data.draw(st.integers()), int) and isinstance(data.draw(st.text()), str)
'''


def test_a_property_whose_share_is_spent_still_runs_its_minimum_and_says_it_was_cut(tmp_path):
    (tmp_path / 'test_prop.py').write_text(PROPERTY)
    env = dict(os.environ, MTD_FUZZ_BUDGET='0', PYTHONPATH=str(Path(__file__).parent))
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'fuzz_budget', '-p', 'no:cacheprovider',
                           str(tmp_path / 'test_prop.py')], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert '2 passed' in proc.stdout, proc.stdout
    for name in ('test_a_property ', 'test_a_property_that_draws_in_its_body '):
        row = next(line for line in proc.stdout.splitlines() if line.startswith(name))
        assert int(row.split()[1]) == MIN_RUN >= 10 and row.endswith('passed, cut short: its share was spent'), row
