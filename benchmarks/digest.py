"""Digests of full-length in-process runs: the proof that a speed change changes no number.

    .venv/bin/python benchmarks/digest.py --out /tmp/digest-base.json     # before the change
    .venv/bin/python benchmarks/digest.py --check /tmp/digest-base.json   # after it: exit 1 if any run differs

Every config of engine_speed.CONFIGS x both cases x every algorithm (the
paper's three, and the baselines for the world's stepping alone), runs
0 .. N - 1 of seed 1 at the scenario's own length (600 warm-up + 1000
steps): one sha256 per run over its per-step detection counts, the sensors'
trails, the peer messages' wire bytes, and through `on_step` every step's
commands and the messages' contents (position, goal, targets, plan), and one
sha256 over all runs. Runs are deterministic, so equal digests mean equal
runs, bit for bit.
"""

import argparse
import concurrent.futures
import hashlib
import json
import os
import sys
import time

import numpy as np

from mtd_core import engine
from mtd_core.scenario import CASES, load_scenario

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from engine_speed import CONFIGS  # noqa: E402

ALGORITHMS = ('krishna', 'parker', 'sj', 'stationary', 'random', 'local')
SEED = 1


def run_digest(task):
    """(key, sha256 hex, seconds) of one run."""
    config, case, algorithm, run = task
    scenario = load_scenario(config)
    h = hashlib.sha256()

    def on_step(snap, commands, messages):
        h.update(np.ascontiguousarray(commands, dtype=float).tobytes())
        for m in messages:
            h.update(np.array([m.sensor_id, m.step], dtype=np.int64).tobytes())
            h.update(np.array([*m.position, *m.goal], dtype=float).tobytes())
            h.update(np.asarray(m.targets, dtype=float).reshape(-1, 5).tobytes())
            h.update(np.asarray(m.plan, dtype=float).reshape(-1, 2).tobytes())

    start = time.perf_counter()
    result = engine.run_once(scenario, case, algorithm, SEED, run, keep_trails=True, on_step=on_step)
    seconds = time.perf_counter() - start
    for a in (result.counts, result.trails, result.peer_bytes):
        h.update(np.ascontiguousarray(a).tobytes())
    return f'{config}/{case}/{algorithm}/{run}', h.hexdigest(), seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=2, help='runs 0 .. N - 1 of each cell (default 2)')
    parser.add_argument('--configs', nargs='+', default=list(CONFIGS), choices=CONFIGS)
    parser.add_argument('--algorithms', nargs='+', default=list(ALGORITHMS))
    parser.add_argument('--cases', nargs='+', default=list(CASES), choices=CASES)
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--out', help='save the digests as JSON')
    parser.add_argument('--check', help='compare with a saved JSON; exit 1 naming the runs that differ')
    args = parser.parse_args()

    # The longest runs first, so the workers finish together.
    order = {a: k for k, a in enumerate(ALGORITHMS)}
    tasks = sorted(((c, case, a, r) for c in args.configs for case in args.cases for a in args.algorithms
                    for r in range(args.runs)), key=lambda t: (order.get(t[2], -1), t))
    start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(run_digest, tasks))
    wall = time.perf_counter() - start
    runs = {key: digest for key, digest, _ in sorted(results)}
    total = hashlib.sha256(''.join(f'{k} {v}\n' for k, v in runs.items()).encode()).hexdigest()
    for key, digest, seconds in sorted(results):
        print(f'{key:<40} {digest}  {seconds:6.2f} s')
    print(f'all {len(runs)} runs: {total}  ({wall:.1f} s wall, {args.jobs} jobs)')
    per_algorithm = {}
    for key, _, seconds in results:
        per_algorithm.setdefault(key.split('/')[2], []).append(seconds)
    print('  '.join(f'{a} {sum(s):.1f} s' for a, s in per_algorithm.items()))

    if args.out:
        with open(args.out, 'w') as f:
            json.dump({'runs': runs, 'all': total}, f, indent=1, sort_keys=True)
    if args.check:
        with open(args.check) as f:
            saved = json.load(f)['runs']
        differ = [k for k in runs if k in saved and saved[k] != runs[k]]
        missing = [k for k in runs if k not in saved]
        for k in differ:
            print(f'DIFFERS: {k}')
        for k in missing:
            print(f'not in {args.check}: {k}')
        if differ or missing:
            print(f'digest check FAILED: {len(differ)} of {len(runs)} runs differ, {len(missing)} not saved')
            sys.exit(1)
        print(f'digest check passed: {len(runs)} runs identical to {args.check}')


if __name__ == '__main__':
    main()
