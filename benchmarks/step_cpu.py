"""Where a distributed step's CPU goes: CPU milliseconds per lockstep step of each process of a launch.

    .venv/bin/python benchmarks/step_cpu.py [--steps 300 1300] [--agents-per-process 1 5] [--algorithms parker]

Each configuration is launched twice, `--steps` S1 and S2 lockstep steps
(the same warm-up), and every process's user + system CPU time is read from
/proc every 20 ms until it exits. The difference of the two launches'
totals over S2 - S1 is the CPU of the lockstep steps alone: start-up,
imports, the world's warm-up and the wind-down are in both and cancel.
On 2 cores a step can take no less wall time than the sum over the
processes divided by 2 (and no less than the busiest process's share):
the figures say which floor binds. The bare ping-pong's CPU per tick
(benchmarks/pingpong.py) is measured the same way, from 3 S1 and 3 S2
ticks, for scale. With --floor, each algorithm's same-traffic floor
(`pingpong.floor_rate`) is measured the same way, from S1 and S2 steps,
just before its launches.
"""

import argparse
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from pingpong import bare_rate, floor_rate  # noqa: E402

from mtd_bringup.launch import degraded_lines, launch_run  # noqa: E402
from mtd_core.scenario import load_scenario, resolve_path  # noqa: E402

TICK = os.sysconf('SC_CLK_TCK')


def cpu_s(pid):
    """User + system CPU seconds of process `pid` (None once it is gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK


class Sampler:
    """The last CPU seconds read of every process of a ProcessGroup, read every 20 ms until `stop`."""

    def __init__(self):
        self.last, self.stopped = {}, threading.Event()

    def start(self, procs):
        threading.Thread(target=self.loop, args=(procs,), daemon=True).start()

    def loop(self, procs):
        while not self.stopped.is_set():
            for name, proc in list(procs.children.items()):
                seconds = cpu_s(proc.pid)
                if seconds is not None:
                    self.last[name] = seconds
            time.sleep(0.02)

    def stop(self):
        self.stopped.set()
        return self.last


def launch_cpu(algorithm, case, steps, warmup, agents_per_process):
    """({process name: CPU s}, lockstep wall s) of one launch."""
    sampler = Sampler()
    summary = launch_run(load_scenario('standard'), str(resolve_path('standard').resolve()), case, algorithm, 1, 0,
                         steps, warmup, None, on_start=lambda domain_id, procs: sampler.start(procs),
                         agents_per_process=agents_per_process)
    cpu = sampler.stop()
    if degraded_lines(summary):
        raise SystemExit(f'{algorithm}, K={agents_per_process}: the run was not whole, no figure: '
                         + '; '.join(degraded_lines(summary)[:3]))
    end = next(e for e in summary['events'] if e.get('event') == 'end')
    return cpu, end['wall_s']


def pingpong_cpu(ticks):
    """({process name: CPU s}, ticks/s) of one bare ping-pong."""
    sampler = Sampler()
    rate = bare_rate(5, ticks, on_start=sampler.start)
    return sampler.stop(), rate


def floor_cpu(algorithm, steps):
    """({process name: CPU s}, steps/s) of one same-traffic floor of `steps` steps."""
    sampler = Sampler()
    rate = floor_rate(algorithm, 5, steps, min(100, steps - 1), on_start=sampler.start)
    return sampler.stop(), rate


def ms_per_unit(cpu_short, cpu_long, units):
    """{process: CPU ms per step (or tick)} from the CPU seconds of a short and a long launch `units` apart."""
    return {name: (cpu_long[name] - cpu_short.get(name, 0.0)) / units * 1e3 for name in cpu_long}


def kind_of(name):
    return 'agents' if name.startswith('agent') else name


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, nargs=2, default=[300, 1300], metavar=('S1', 'S2'))
    parser.add_argument('--warmup', type=int, default=600)
    parser.add_argument('--algorithms', nargs='+', default=['parker'])
    parser.add_argument('--agents-per-process', type=int, nargs='+', default=[1, 5], metavar='K')
    parser.add_argument('--floor', action='store_true', help="also each algorithm's same-traffic floor")
    args = parser.parse_args()
    short, long = args.steps
    if not 0 < short < long:
        parser.error('--steps S1 S2 needs 0 < S1 < S2')
    print(f'CPU ms per lockstep step, from launches of {short} and {long} steps (the difference over {long - short})')
    print(f'{"algorithm":<9} {"K":>2} {"world":>7} {"evaluator":>9} {"agents":>7} {"busiest agent proc":>18} '
          f'{"all":>7} {"all / 2 cores":>13} {"measured ms/step":>16}')
    (cpu_a, rate_a), (cpu_b, rate_b) = (pingpong_cpu(ticks) for ticks in (3 * short, 3 * long))
    per_tick = ms_per_unit(cpu_a, cpu_b, 3 * long - 3 * short)
    agents = sum(ms for name, ms in per_tick.items() if kind_of(name) == 'agents')
    total = sum(per_tick.values())
    print(f'{"ping-pong":<9} {"":>2} {per_tick["world"]:7.2f} {"":>9} {agents:7.2f} '
          f'{max(ms for name, ms in per_tick.items() if kind_of(name) == "agents"):18.2f} {total:7.2f} '
          f'{total / 2:13.2f} {1e3 / rate_b:16.2f}')
    for algorithm in args.algorithms:
        case = 'unknown' if algorithm == 'sj' else 'known'
        if args.floor:
            (cpu_a, _), (cpu_b, rate_b) = (floor_cpu(algorithm, s) for s in (short, long))
            per_step = ms_per_unit(cpu_a, cpu_b, long - short)
            agents = [ms for name, ms in per_step.items() if kind_of(name) == 'agents']
            total = sum(per_step.values())
            print(f'{"floor":<9} {"":>2} {per_step["world"]:7.2f} {per_step["evaluator"]:9.2f} {sum(agents):7.2f} '
                  f'{max(agents):18.2f} {total:7.2f} {total / 2:13.2f} {1e3 / rate_b:16.2f}   (sizes of {algorithm})')
        for k in args.agents_per_process:
            (cpu_a, wall_a), (cpu_b, wall_b) = (launch_cpu(algorithm, case, s, args.warmup, k) for s in (short, long))
            per_step = ms_per_unit(cpu_a, cpu_b, long - short)
            kinds = {}
            for name, ms in per_step.items():
                kinds[kind_of(name)] = kinds.get(kind_of(name), 0.0) + ms
            busiest = max(ms for name, ms in per_step.items() if kind_of(name) == 'agents')
            total = sum(per_step.values())
            wall = (wall_b - wall_a) / (long - short) * 1e3
            print(f'{algorithm:<9} {k:>2} {kinds["world"]:7.2f} {kinds["evaluator"]:9.2f} {kinds["agents"]:7.2f} '
                  f'{busiest:18.2f} {total:7.2f} {total / 2:13.2f} {wall:16.2f}')


if __name__ == '__main__':
    main()
