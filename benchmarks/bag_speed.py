"""Bag throughput: `mtd report` (offline re-evaluation) and `mtd replay --fast` in steps/s.

    .venv/bin/python benchmarks/bag_speed.py [--steps 1000]

The bag is recorded by `mtd sim --bag` (the same file a distributed run
records); the recorder's cost on a distributed run is in distributed_speed.py.
"""

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mtd_bringup import report
from mtd_bringup.cli import main as mtd
from mtd_bringup.processes import DomainLease, isolated_env


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'run.mcap'
        mtd(['sim', '--case', 'unknown', '--algorithm', 'sj', '--steps', str(args.steps), '--bag', str(bag), '--json'])
        size = bag.stat().st_size
        start = time.perf_counter()
        result = report.analyse(bag)
        seconds = time.perf_counter() - start
        print(f'bag: {args.steps} steps, {size / 1000:.0f} KB ({size / args.steps:.0f} B per step)')
        print(f'mtd report (analyse): {len(result.counts) / seconds:.0f} steps/s ({seconds:.2f} s)')
        with DomainLease() as lease:
            proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(bag), '--fast',
                                   '--delay', '0'], env=isolated_env(lease.domain_id), capture_output=True,
                                  text=True, timeout=600)
        line = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr.strip()
        rate = re.search(r'([0-9]+) steps/s', line)
        print(f'mtd replay --fast (no subscriber): {rate.group(1) if rate else "?"} steps/s  [{line}]')


if __name__ == '__main__':
    main()
