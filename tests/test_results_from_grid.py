"""docs/results_from_grid.py refuses a grid that is not the paper's whole grid, in one line, and writes nothing."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'docs' / 'results_from_grid.py'
PAPER = ROOT.parent / 'shared' / 'data' / 'paper-table2a.csv'


def refuse(grid, docs):
    out = subprocess.run([sys.executable, str(SCRIPT), str(grid), '--paper', str(PAPER), '--docs', str(docs)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == '', out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('results_from_grid: ') and 'Traceback' not in out.stderr
    return lines[0]


@pytest.fixture
def docs(tmp_path):
    copy = tmp_path / 'docs'
    (copy / 'img').mkdir(parents=True)
    for name in ('results.md', 'table2.csv', 'ceiling.csv'):
        shutil.copyfile(ROOT / 'docs' / name, copy / name)
    return copy


def unchanged(docs):
    return all((docs / name).read_bytes() == (ROOT / 'docs' / name).read_bytes()
               for name in ('results.md', 'table2.csv', 'ceiling.csv')) and not any((docs / 'img').iterdir())


def test_an_unfinished_grid_is_refused_and_nothing_is_written(tmp_path, docs):
    grid = tmp_path / 'grid'
    grid.mkdir()
    assert 'is missing: the grid has not finished' in refuse(grid, docs)
    assert unchanged(docs)


def test_a_grid_of_other_parameters_is_refused_and_nothing_is_written(tmp_path, docs):
    grid = tmp_path / 'grid'
    grid.mkdir()
    for name in ('table2.csv', 'ceiling.csv', 'table2.md', 'paper.md', 'ranking.md', 'runs.jsonl',
                 'k_histograms.png', 'trails_krishna.png', 'trails_parker.png', 'trails_sj.png'):
        (grid / name).write_text('')
    (grid / 'grid.json').write_text(json.dumps({'seed': 1, 'steps': 20, 'warmup': 20}))
    assert 'grid.json' in refuse(grid, docs) and 'not the paper grid' in refuse(grid, docs)
    assert unchanged(docs)
