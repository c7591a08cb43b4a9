"""The distributed lockstep rate of this tree against another checkout, in alternating (paired) runs.

    git worktree add --detach ../before REV
    (cd ../before/ros2_ws && AMENT_PREFIX_PATH=$PWD/../../main/.venv ../../main/.venv/bin/colcon build --symlink-install)
    .venv/bin/python benchmarks/paired_speed.py --before ../before [--pairs 4] [--steps 1000]

Single launches on a shared 2-core machine spread by about 10 %, so a change's cost is only visible as
the mean of runs taken in turns: before, after, before, after. Each run is one `launch_run` of the
standard scenario (seed 1, 600 warm-up steps), and its rate is the measured steps over the end
event's `wall_s` (the lockstep alone; start-up and warm-up are not in it).
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path

ONE_RUN = '''
import sys
from mtd_bringup.launch import launch_run
from mtd_core.scenario import load_scenario, resolve_path
scenario = load_scenario('standard')
summary = launch_run(scenario, str(resolve_path('standard').resolve()), sys.argv[2], sys.argv[1], 1, 0,
                     int(sys.argv[3]), 600, None)
end = next(e for e in summary['events'] if e['event'] == 'end')
print(int(sys.argv[3]) / end['wall_s'])
'''
PACKAGES = ('mtd_core', 'mtd_interfaces', 'mtd_bringup', 'mtd_world', 'mtd_sensor_agent', 'mtd_evaluator')


def rate(tree, algorithm, case, steps):
    """One launch with `tree`'s sources (its own ros2_ws build); steps/s."""
    env = dict(os.environ)
    if tree is not None:
        env['PYTHONPATH'] = os.pathsep.join(str(Path(tree) / 'src' / p) for p in PACKAGES)
    out = subprocess.run([sys.executable, '-c', ONE_RUN, algorithm, case, str(steps)], env=env, check=True,
                         capture_output=True, text=True, timeout=1800).stdout
    return float(out.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--before', required=True, help='the other checkout (with its own ros2_ws build)')
    parser.add_argument('--pairs', type=int, default=4)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--cases', nargs='+', default=['parker:known', 'sj:unknown'], metavar='ALG:CASE')
    args = parser.parse_args()
    if not (Path(args.before) / 'ros2_ws' / 'install').is_dir():
        parser.error(f'{args.before} has no ros2_ws/install: build it with colcon first (see the docstring)')
    print('| | before (steps/s) | after | after / before |\n|---|---|---|---|')
    for item in args.cases:
        algorithm, case = item.split(':')
        before, after = [], []
        for _ in range(args.pairs):
            before.append(rate(args.before, algorithm, case, args.steps))
            after.append(rate(None, algorithm, case, args.steps))
        mean_b, mean_a = sum(before) / len(before), sum(after) / len(after)
        print(f'| {algorithm}, {case} | {", ".join(f"{r:.1f}" for r in before)} (mean {mean_b:.1f}) | '
              f'{", ".join(f"{r:.1f}" for r in after)} (mean {mean_a:.1f}) | {mean_a / mean_b:.2f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
