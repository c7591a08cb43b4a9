"""What the executor and the grouping of agents do to the distributed lockstep, in launches taken in turns.

    .venv/bin/python benchmarks/executor_speed.py [--pairs 3] [--steps 1000] [--hang-check 0]

Each pair is two launches of the standard scenario (seed 1, 600 warm-up steps), one with every
process on rclpy's SingleThreadedExecutor (MTD_EXECUTOR=single), one on the EventsExecutor (the
default), in a process of their own. Then, on the default executor, one launch with one agent per
process and one with all five agents in one (--agents-per-process 5), with the bare 5-agent
ping-pong (benchmarks/pingpong.py) before and after. A launch's rate is its measured steps over the
end event's `wall_s` (the lockstep alone: start-up and warm-up are not in it). `--hang-check N`
first runs N short launches (300 steps, sj/parker/krishna/random in turn, two at a time) on the
default executor and counts the ones that did not finish whole within 200 s.
"""

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from pingpong import bare_rate  # noqa: E402

ONE_RUN = '''
import json, sys
from mtd_bringup.launch import launch_run
from mtd_core.scenario import load_scenario, resolve_path
algorithm, case, steps, seed, k = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
scenario = load_scenario('standard')
summary = launch_run(scenario, str(resolve_path('standard').resolve()), case, algorithm, seed, 0, steps, 600, None,
                     agents_per_process=k)
end = next(e for e in summary['events'] if e['event'] == 'end')
whole = summary['complete'] and not any(summary.get(key) for key in ('dead', 'degraded', 'missing', 'short'))
print(json.dumps({'rate': steps / end['wall_s'], 'whole': bool(whole)}))
'''
RUNS = (('sj', 'unknown'), ('parker', 'known'), ('krishna', 'known'))


def launch(algorithm, case, steps, executor='events', seed=1, k=1, timeout=600):
    """{'rate': steps/s, 'whole': bool} of one launch in a fresh interpreter, or None if it did not finish."""
    env = dict(os.environ, MTD_EXECUTOR=executor)
    try:
        out = subprocess.run([sys.executable, '-c', ONE_RUN, algorithm, case, str(steps), str(seed), str(k)], env=env,
                             capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    lines = out.stdout.strip().splitlines()
    return json.loads(lines[-1]) if out.returncode == 0 and lines else None


def hang_check(n):
    jobs = [(a, c, 1 + i // 4) for i, (a, c) in zip(range(n), [*RUNS, ('random', 'unknown')] * n)]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda j: launch(j[0], j[1], 300, seed=j[2], timeout=200), jobs))
    bad = sum(1 for r in results if r is None or not r['whole'])
    print(f'hang check: {n - bad} of {n} launches of 300 steps finished whole (two at a time)')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=3)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--hang-check', type=int, default=0, metavar='N')
    args = parser.parse_args()
    if args.hang_check:
        hang_check(args.hang_check)
    print('| | single (steps/s) | events | events / single |\n|---|---|---|---|')
    for algorithm, case in RUNS[:2]:
        rates = {'single': [], 'events': []}
        for _ in range(args.pairs):
            for executor in rates:
                result = launch(algorithm, case, args.steps, executor)
                rates[executor].append(result['rate'] if result else float('nan'))
        mean = {e: sum(r) / len(r) for e, r in rates.items()}
        print(f'| {algorithm}, {case} | {", ".join(f"{r:.1f}" for r in rates["single"])} (mean {mean["single"]:.1f}) | '
              f'{", ".join(f"{r:.1f}" for r in rates["events"])} (mean {mean["events"]:.1f}) | '
              f'{mean["events"] / mean["single"]:.2f} |')
    before = bare_rate(5, 3000)
    rows = []
    for algorithm, case in RUNS:
        for k in (1, 5):
            result = launch(algorithm, case, args.steps, k=k)
            rows.append((algorithm, case, k, result['rate'] if result else float('nan')))
    after = bare_rate(5, 3000)
    print(f'\nbare 5-agent ping-pong: {before:.0f} ticks/s before, {after:.0f} after')
    print('| | agents per process | steps/s | ratio to the ping-pong (mean of before and after) |\n|---|---|---|---|')
    for algorithm, case, k, rate in rows:
        print(f'| {algorithm}, {case} | {k} | {rate:.1f} | {2 * rate / (before + after):.2f} |')


if __name__ == '__main__':
    main()
