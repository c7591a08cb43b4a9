"""Distributed speed: steps/s of the standard scenario per algorithm beside the bare
5-agent lockstep ping-pong over the same DDS, measured in the same run, and the
resident memory of each agent process.

    .venv/bin/python benchmarks/distributed_speed.py [--steps 1000] [--bag] [--agents-per-process 1 5]

With several --agents-per-process values, each algorithm runs once per value
(K agent nodes to a process, `mtd launch --agents-per-process K`). With
--pingpong-each, every launch is put between two ping-pongs and its ratio is to
their mean: on a host whose speed drifts, the ping-pong of the same minute.

    .venv/bin/python benchmarks/distributed_speed.py --floor 4 [--steps 1200 --short 200] [--algorithms parker]

With --floor P, each algorithm instead runs P alternating pairs of its
same-traffic floor (`pingpong.floor_rate`: mtd's own deliveries with the
algorithm's message sizes and nothing else, the steps after the first
`--short`) and its launch, timed as the difference of a `--steps` and a
`--short` launch (their lockstep wall times: start-up, the first steps and
the wind-down cancel), and prints each pair's ratio and their mean. With
--before TREE (another checkout with its own ros2_ws build, as for
trees.py) each pair also launches that tree's code, in the same
minute, and prints its ratio and the after / before ratio.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from pingpong import bare_rate, floor_rate  # noqa: E402
from trees import PACKAGES  # noqa: E402

from mtd_bringup.launch import degraded_lines, launch_run  # noqa: E402
from mtd_core.scenario import load_scenario, resolve_path  # noqa: E402


def rss_mib(pid):
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def measure(algorithm, case, steps, warmup, bag, agents_per_process=1):
    scenario = load_scenario('standard')
    peak = {}
    stop = threading.Event()

    def sample(domain_id, procs):
        def loop():
            while not stop.is_set():
                for name, proc in procs.children.items():
                    peak[name] = max(peak.get(name, 0.0), rss_mib(proc.pid))
                time.sleep(0.5)
        threading.Thread(target=loop, daemon=True).start()

    with tempfile.TemporaryDirectory() as tmp:
        bag_path = Path(tmp) / 'run.mcap' if bag else None
        summary = launch_run(scenario, str(resolve_path('standard').resolve()), case, algorithm, 1, 0,
                             steps, warmup, bag_path, on_start=sample, agents_per_process=agents_per_process)
        bag_size = bag_path.stat().st_size if bag else 0
    stop.set()
    end = next(e for e in summary['events'] if e.get('event') == 'end')
    if degraded_lines(summary):
        raise SystemExit(f'{algorithm}, {agents_per_process} agents a process: the run was not whole, no figure: '
                         + '; '.join(degraded_lines(summary)[:3]))
    agents = [v for k, v in peak.items() if k.startswith('agent')]
    rate = steps / end['wall_s']        # wall_s times the lockstep steps only: the warm-up runs before it
    return rate, sum(agents) / len(agents), peak.get('world', 0), peak.get('evaluator', 0), bag_size


ONE_WALL = '''
import sys
sys.path.insert(0, sys.argv[1])
from distributed_speed import launch_wall
print(launch_wall(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])))
'''


def tree_wall(tree, algorithm, case, steps, warmup):
    """`launch_wall` with the sources of `tree` (its own ros2_ws build), in a process of its own."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(Path(tree) / 'src' / p) for p in PACKAGES))
    out = subprocess.run([sys.executable, '-c', ONE_WALL, str(Path(__file__).parent), algorithm, case, str(steps),
                          str(warmup)], env=env, check=True, capture_output=True, text=True, timeout=1800).stdout
    return float(out.strip().splitlines()[-1])


def launch_wall(algorithm, case, steps, warmup):
    """The lockstep wall seconds (the end event's `wall_s`) of one whole launch at one agent a process."""
    summary = launch_run(load_scenario('standard'), str(resolve_path('standard').resolve()), case, algorithm, 1, 0,
                         steps, warmup, None)
    if degraded_lines(summary):
        raise SystemExit(f'{algorithm}: the run was not whole, no figure: ' + '; '.join(degraded_lines(summary)[:3]))
    return next(e for e in summary['events'] if e.get('event') == 'end')['wall_s']


def against_floor(algorithms, pairs, long, short, warmup, before=None):
    """Launch steps/s over the same-traffic floor's, in `pairs` alternating pairs per algorithm (and `before`'s)."""
    print(f'{"algorithm":<9} {"pair":>4} {"floor":>7} {"launch":>7} {"ratio":>6}'
          + (f' {"before":>7} {"ratio":>6} {"after/before":>12}' if before else '')
          + f'   (steps/s; launch = ({long} - {short}) steps over the difference of the two launches lockstep wall times)',
          flush=True)
    for algorithm in algorithms:
        case = 'unknown' if algorithm == 'sj' else 'known'
        ratios, old_ratios = [], []
        for pair in range(pairs):
            floor = floor_rate(algorithm, 5, long, short)
            line = f'{algorithm:<9} {pair + 1:>4} {floor:7.1f}'
            if before:
                old = (long - short) / (tree_wall(before, algorithm, case, long, warmup)
                                        - tree_wall(before, algorithm, case, short, warmup))
                old_ratios.append(old / floor)
            rate = (long - short) / (launch_wall(algorithm, case, long, warmup)
                                     - launch_wall(algorithm, case, short, warmup))
            ratios.append(rate / floor)
            line += f' {rate:7.1f} {rate / floor:6.3f}'
            if before:
                line += f' {old:7.1f} {old / floor:6.3f} {rate / old:12.3f}'
            print(line, flush=True)
        summary = f'{algorithm:<9} mean ratio {mean(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f})'
        if before:
            summary += f'; before {mean(old_ratios):.3f}; after/before {mean(ratios) / mean(old_ratios):.3f}'
        print(summary, flush=True)


def mean(values):
    return sum(values) / len(values)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=600)
    parser.add_argument('--bag', action='store_true', help='also measure with the MCAP recorder on')
    parser.add_argument('--algorithms', nargs='+', default=['krishna', 'parker', 'sj'])
    parser.add_argument('--agents-per-process', type=int, nargs='+', default=[1], metavar='K')
    parser.add_argument('--pingpong-each', action='store_true', help='a ping-pong before and after every launch')
    parser.add_argument('--floor', type=int, metavar='PAIRS', help='launch against its same-traffic floor, in pairs')
    parser.add_argument('--short', type=int, default=200, help='with --floor: the short launch, in steps')
    parser.add_argument('--before', metavar='TREE', help='with --floor: also launch this checkout in every pair')
    args = parser.parse_args()
    if args.floor is not None:
        if args.floor < 1 or not 0 < args.short < args.steps:
            parser.error('--floor needs at least 1 pair and 0 < --short < --steps')
        if args.before and not (Path(args.before) / 'ros2_ws' / 'install').is_dir():
            parser.error(f'{args.before} has no ros2_ws/install: build it with colcon first (see trees.py)')
        against_floor(args.algorithms, args.floor, args.steps, args.short, args.warmup, args.before)
        return
    bare = bare_rate(5, 3000)
    print(f'bare 5-agent lockstep ping-pong (std_msgs/UInt64, reliable): {bare:.0f} ticks/s')
    print(f'{"algorithm":<9} {"case":<8} {"K":>2} {"bag":<4} {"steps/s":>8} {"ping-pong":>9} {"ratio":>6} '
          f'{"agent proc MiB":>14} {"world MiB":>10} {"eval MiB":>9} {"bag KB/1000 steps":>18}')
    for algorithm in args.algorithms:
        for k, bag in [(k, bag) for k in args.agents_per_process for bag in ([False, True] if args.bag else [False])]:
            case = 'unknown' if algorithm == 'sj' else 'known'
            rate, agent, world, evaluator, size = measure(algorithm, case, args.steps, args.warmup, bag, k)
            if args.pingpong_each:
                after = bare_rate(5, 3000)
                bare, reference = after, (bare + after) / 2
            else:
                reference = bare
            per_k = size / (args.steps + args.warmup) * 1000 / 1000 if bag else 0
            print(f'{algorithm:<9} {case:<8} {k:>2} {"yes" if bag else "no":<4} {rate:8.0f} {reference:9.0f} '
                  f'{rate / reference:6.2f} '
                  f'{agent:14.0f} {world:10.0f} {evaluator:9.0f} {per_k:18.0f}')
    print(f'ping-pong again after the runs: {bare_rate(5, 3000):.0f} ticks/s')


if __name__ == '__main__':
    main()
