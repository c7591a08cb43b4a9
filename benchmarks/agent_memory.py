"""Resident memory of every process of a launch over a whole run, one agent a process and K agents a process.

    .venv/bin/python benchmarks/agent_memory.py [--algorithm krishna] [--case known] [--steps 1000] [--warmup W] [--k 1 5]

Each K is one whole `mtd launch` of the standard scenario (seed 1). Every
process's RSS is sampled every --period seconds from the moment it starts
to the moment the run is over; the table gives each process's peak and its
last sample, and for a process of K agents the peak per agent as well, which
is what issue #20's bound (a Krishna agent under 250 MB at K = 1) is about.
The run must be whole and equal `mtd sim`'s counts, or the figures are not
reported.
"""

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
from tables import markdown

from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario

MIB = 2 ** 20
BOUND_MB = 250              # issue #20: a Krishna agent at K = 1 stays under 250 MB (10**6 bytes)
NODES = ('world', 'evaluator', 'foxglove')


def group_ids(name):
    """(first, last + 1) of a group process's sensor ids, from its name agents_I-J."""
    first, last = name.removeprefix('agents_').split('-')
    return int(first), int(last) + 1


def sampled_launch(scenario, algorithm, case, steps, warmup, seed, k, period, workdir):
    """{process name: [RSS MiB samples]} of one whole launch; SystemExit if the run is not whole or not == sim."""
    from mtd_bringup.launch import launch_run
    samples, stop = {}, threading.Event()

    def on_start(domain_id, procs):
        def loop():
            while not stop.is_set():
                for name, proc in list(procs.children.items()):
                    try:
                        rss = psutil.Process(proc.pid).memory_info().rss
                    except psutil.Error:
                        continue
                    if rss:                     # 0: the process has exited and not been reaped yet
                        samples.setdefault(name, []).append(rss / MIB)
                time.sleep(period)
        threading.Thread(target=loop, daemon=True).start()

    path = Path(workdir) / f'{scenario.name}.yaml'
    path.write_text(scenario.text, encoding='utf-8')
    try:
        summary = launch_run(scenario, str(path), case, algorithm, seed, 0, steps, warmup, None,
                             on_start=on_start, agents_per_process=k, startup_timeout=300.0)
    finally:
        stop.set()
    if not summary['complete'] or summary['dead'] or summary.get('missing') or summary.get('short'):
        raise SystemExit(f'agent_memory.py: K={k}: not a whole run (dead {summary["dead"]}, '
                         f'missing {summary.get("missing")})')
    counts = np.array(summary['counts']).reshape(-1, scenario.n_sensors + 1)
    sim = run_once(scenario, case, algorithm, seed, 0, steps, warmup).counts
    if not np.array_equal(counts, sim):
        raise SystemExit(f'agent_memory.py: K={k}: the launch differs from mtd sim')
    return samples


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='standard')
    parser.add_argument('--algorithm', default='krishna')
    parser.add_argument('--case', default='known')
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=None, help="warm-up steps (default: the scenario's)")
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--k', type=int, nargs='+', default=[1, 5], help='agents a process, one launch each')
    parser.add_argument('--period', type=float, default=0.5, help='seconds between two samples')
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    warmup = scenario.warmup if args.warmup is None else args.warmup
    agents, nodes = [], []
    for k in args.k:
        with tempfile.TemporaryDirectory(prefix='mtd-memory-') as workdir:
            samples = sampled_launch(scenario, args.algorithm, args.case, args.steps, warmup, args.seed, k,
                                     args.period, workdir)
        for name, rss in sorted(samples.items()):
            row = [k, name, len(rss), f'{max(rss):.0f}', f'{rss[-1]:.0f}']
            if name in NODES:
                nodes.append(row)
                continue
            held = len(range(*group_ids(name))) if name.startswith('agents_') else 1
            per_agent = max(rss) / held * MIB / 1e6
            agents.append([*row[:2], held, *row[2:], f'{per_agent:.0f}', f'{per_agent / BOUND_MB:.3f}'])
    print(markdown(['K', 'process', 'agents', 'samples', 'peak MiB', 'end MiB', 'peak MB an agent',
                    f'/ {BOUND_MB} MB'], agents))
    print()
    print(markdown(['K', 'process', 'samples', 'peak MiB', 'end MiB'], nodes))
    return 0


if __name__ == '__main__':
    sys.exit(main())
