"""Bag throughput: `mtd report` (offline re-evaluation) and `mtd replay --fast` in steps/s, against `mtd sim`.

    .venv/bin/python benchmarks/bag_speed.py [--steps 1000]

The bag is recorded by `mtd sim --bag` (the same file a distributed run
records; the recorder's cost on a distributed run is in
distributed_speed.py --bag). The reference is the same run's `mtd sim`
without a bag, timed in the same process: what reading a bag back costs
against computing the run again. Rates are of the measured steps; `mtd
sim` and `mtd report` in CPU time of this process, `mtd replay`'s as it
reports it (its own process, publishing every message of the bag).
"""

import argparse
import contextlib
import io
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tables import markdown

from mtd_bringup import report
from mtd_bringup.cli import main as mtd
from mtd_bringup.processes import DomainLease, isolated_env
from mtd_core import engine
from mtd_core.scenario import load_scenario


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=1000)
    args = parser.parse_args()
    scenario = load_scenario('standard')
    engine.run_once(scenario, 'unknown', 'sj', 1, 99, 50, 50)           # the kernels and caches, once
    started = []                                                        # at the first measured step
    engine.run_once(scenario, 'unknown', 'sj', 1, 0, args.steps,
                    on_step=lambda *_: started or started.append(time.process_time()))
    sim = (args.steps - 1) / (time.process_time() - started[0])
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run.mcap'
        with contextlib.redirect_stdout(io.StringIO()):
            mtd(['sim', '--case', 'unknown', '--algorithm', 'sj', '--steps', str(args.steps), '--bag', str(bag), '--json'])
        size = bag.stat().st_size
        start = time.process_time()
        result = report.analyse(bag)
        analysed = len(result.counts) / (time.process_time() - start)
        with DomainLease() as lease:
            proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(bag), '--fast',
                                   '--delay', '0'], env=isolated_env(lease.domain_id), capture_output=True,
                                  text=True, timeout=600)
        line = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr.strip()
        found = re.search(r'([0-9]+) steps/s', line)
        if not found:
            raise SystemExit(f'mtd replay printed no rate: {line}')
        replay = float(found.group(1))
    print(f'\nsj, unknown, standard scenario, {args.steps} steps: bag {size / 1000:.0f} KB '
          f'({size / args.steps:.0f} B a step)')
    print(markdown(('', 'steps/s', '/ mtd sim'),
                   [('`mtd sim` (engine.run_once, no bag)', f'{sim:.0f}', '1.00'),
                    ('`mtd report` (read, decode, re-evaluate every step)', f'{analysed:.0f}', f'{analysed / sim:.2f}'),
                    ('`mtd replay --fast`, no subscriber', f'{replay:.0f}', f'{replay / sim:.2f}')]))


if __name__ == '__main__':
    main()
