"""How cost grows: steps/s, resident memory and bytes per step against the sensors and the targets in the area.

    .venv/bin/python benchmarks/cost_growth.py [--algorithm parker] [--steps 60] [--out docs]

Two sweeps, each in-process (`run_once`) and distributed (`launch_run`):
  * sensors 5, 10, 20, 50 with targets in proportion: the first n starts of
    the bundled sensors50 and lambda = 0.025 x n / 5 (sensors50's reading of
    "proportionally more targets"; n = 5 is the standard scenario);
  * targets: lambda x 1, 4, 16 (0.025, 0.1, 0.4) at the standard 5 sensors.
Distributed runs group the agents K to a process (`--agents-per-process`):
K = all (every agent in one process, up to --all-max sensors), K = 10 (above
10 sensors) and K = 1 (one process per agent, up to --k1-max sensors); the
slope of the total resident memory against the sensors, per K, is the
memory per extra agent.

Timing: in-process, a run of the measured steps minus a run of the warm-up
alone (the same warm-up), in a fresh interpreter per point so its peak
RSS is that point's; distributed, the measured steps over the end event's
`wall_s`, which the world starts after its warm-up. Memory: the peak of the
summed RSS of every process of the run, sampled every 0.25 s. Bytes per
step: in-process the exact CDR size of every peer message; distributed, the
evaluator's meter (every class: agent-to-agent, agent-to-world, world-to-agent).

Writes OUT/cost_growth.csv and OUT/img/cost_growth.png and prints the table.
"""

import argparse
import csv
import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
from tables import markdown

from mtd_core.scenario import load_scenario, parse_scenario, scenario_yaml
from mtd_interfaces import topics

SENSORS = (5, 10, 20, 50)
LAMBDA_X = (1, 4, 16)
BASE_RATE = 0.025
COLUMNS = ('sweep', 'sensors', 'lambda', 'engine', 'k', 'processes', 'steps', 'steps_per_s', 'rss_mib',
           'a2a_bytes_per_step', 'all_bytes_per_step', 'mean_targets', 'equal_to_sim')


def point_scenario(n_sensors, rate):
    """The first `n_sensors` starts of sensors50, its environment, lambda `rate`; written out as YAML."""
    big = load_scenario('sensors50')
    scenario = dataclasses.replace(big, name=f'cost-{n_sensors}s-lambda{rate:g}', sensors=big.sensors[:n_sensors],
                                   emission_rate=float(rate), steps=1000)
    scenario = dataclasses.replace(scenario, text=scenario_yaml(scenario, 'benchmarks/cost_growth.py point'))
    back = parse_scenario(scenario.text, scenario.name)
    assert back.sensors == scenario.sensors and np.array_equal(back.obstacles, scenario.obstacles)
    return scenario


def inprocess_point(n_sensors, rate, algorithm, case, seed, steps):
    """One point in this (fresh) interpreter: steps/s, peak RSS, peer bytes per step, the counts' digest."""
    from mtd_core.engine import run_once
    scenario = point_scenario(n_sensors, rate)
    run_once(scenario, case, algorithm, seed, 0, 5, 20)              # builds the per-process caches
    started = time.perf_counter()
    run_once(scenario, case, algorithm, seed, 0, 0, scenario.warmup)
    warm = time.perf_counter() - started
    started = time.perf_counter()
    result = run_once(scenario, case, algorithm, seed, 0, steps, scenario.warmup)
    took = time.perf_counter() - started - warm
    return {'steps_per_s': steps / took, 'rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            'a2a_bytes_per_step': float(result.peer_bytes.sum()) / steps,
            'mean_targets': float(result.counts.sum(axis=1).mean()), 'counts': result.counts.tolist()}


def inprocess(n_sensors, rate, args):
    out = subprocess.run([sys.executable, __file__, '--inprocess-point', str(n_sensors), str(rate),
                          '--algorithm', args.algorithm, '--case', args.case, '--seed', str(args.seed),
                          '--steps', str(args.inprocess_steps)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def distributed(n_sensors, rate, k, args, workdir):
    from mtd_bringup.launch import launch_run
    from mtd_core.engine import run_once
    scenario = point_scenario(n_sensors, rate)
    path = Path(workdir) / f'{scenario.name}.yaml'
    path.write_text(scenario.text, encoding='utf-8')
    peak, count, stop = [0.0], [0], threading.Event()

    def sample(domain_id, procs):
        def loop():
            while not stop.is_set():
                total, n = 0, 0
                for proc in list(procs.children.values()):
                    try:
                        total += psutil.Process(proc.pid).memory_info().rss
                        n += 1
                    except psutil.Error:
                        pass
                peak[0], count[0] = max(peak[0], total / 2 ** 20), max(count[0], n)
                time.sleep(0.25)
        threading.Thread(target=loop, daemon=True).start()

    for attempt in range(3):
        try:
            summary = launch_run(scenario, str(path.resolve()), args.case, args.algorithm, args.seed, 0, args.steps,
                                 scenario.warmup, None, agent_timeout=args.agent_timeout, on_start=sample,
                                 agents_per_process=k, startup_timeout=300.0)
        finally:
            stop.set()
        if not summary['complete'] or summary['dead'] or summary.get('missing') or summary.get('short'):
            raise SystemExit(f'{scenario.name} K={k}: not a whole run (dead {summary["dead"]}, '
                             f'missing {summary.get("missing")})')
        end = next((e for e in summary['events'] if e.get('event') == 'end'), None)
        if end is not None:
            break
        # The evaluator ends drain_timeout (2 s) after the last step even without the world's end event,
        # which a slow last step (20 agents in one process on a busy core) can make later than that.
        print(f'# {scenario.name} K={k}: the evaluator finished before the end event (no wall_s): again',
              file=sys.stderr, flush=True)
        stop.clear()
    else:
        raise SystemExit(f'{scenario.name} K={k}: three runs without an end event')
    counts = np.array(summary['counts']).reshape(-1, n_sensors + 1)
    sim = run_once(scenario, args.case, args.algorithm, args.seed, 0, args.steps, scenario.warmup).counts
    rows = summary['bandwidth']
    return {'steps_per_s': args.steps / end['wall_s'], 'rss_mib': peak[0], 'processes': count[0],
            'a2a_bytes_per_step': sum(r['bytes_per_step'] for r in rows if r['class'] == topics.AGENT_TO_AGENT),
            'all_bytes_per_step': sum(r['bytes_per_step'] for r in rows),
            'mean_targets': float(counts.sum(axis=1).mean()), 'equal_to_sim': bool(np.array_equal(counts, sim))}


def groupings(n_sensors, sweep, args):
    """The K of the distributed runs of one point: 'all', 10 and 1 where they are affordable."""
    out = ['all'] if n_sensors <= args.all_max else []
    if n_sensors > 10 and sweep == 'sensors':
        out.append(10)
    if n_sensors <= args.k1_max and sweep == 'sensors':
        out.append(1)
    return out


def slope(rows, k):
    """MiB per extra agent: least squares of total RSS against sensors, distributed rows with this K."""
    pts = [(r['sensors'], r['rss_mib']) for r in rows if r['engine'] == 'distributed' and r['k'] == k
           and r['sweep'] == 'sensors']
    if len(pts) < 2:
        return None
    x, y = np.array(pts, dtype=float).T
    return float(np.polyfit(x, y, 1)[0]), len(pts)


def table(rows):
    """The rows as a Markdown table; each distributed row's steps/s also over its point's in-process run's."""
    inprocess = {(r['sweep'], r['sensors'], r['lambda']): r['steps_per_s'] for r in rows if r['engine'] == 'in-process'}
    out = []
    for r in rows:
        equal = '' if r['equal_to_sim'] is None else 'yes' if r['equal_to_sim'] else 'NO'
        base = inprocess.get((r['sweep'], r['sensors'], r['lambda']))
        out.append((r['sweep'], r['sensors'], f'{r["lambda"]:g}', r['engine'], r['k'] or '', r['processes'] or '',
                    f'{r["steps_per_s"]:.1f}', f'{r["steps_per_s"] / base:.3f}' if base else '',
                    f'{r["rss_mib"]:.0f}', f'{r["a2a_bytes_per_step"]:.0f}', f'{r["all_bytes_per_step"] or 0:.0f}',
                    f'{r["mean_targets"]:.1f}', equal))
    return markdown(('sweep', 'sensors', 'lambda', 'engine', 'K', 'processes', 'steps/s', 'distributed / in-process',
                     'RSS MiB, all processes', 'agent-to-agent B/step', 'all classes B/step', 'targets', '= mtd sim'),
                    out)


def plot(rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))

    def series(sweep, engine, k, key):
        sel = [r for r in rows if r['sweep'] == sweep and r['engine'] == engine and r['k'] == k]
        x = [r['sensors'] if sweep == 'sensors' else r['lambda'] / BASE_RATE for r in sel]
        return x, [r[key] for r in sel]

    lines = [('in-process', None, 'in-process'), ('distributed', 'all', 'distributed, K = all'),
             ('distributed', 10, 'distributed, K = 10'), ('distributed', 1, 'distributed, K = 1')]
    for ax, sweep, key, ylabel in [(axes[0][0], 'sensors', 'steps_per_s', 'steps/s'),
                                   (axes[0][1], 'sensors', 'rss_mib', 'resident memory, all processes (MiB)'),
                                   (axes[1][0], 'lambda', 'steps_per_s', 'steps/s')]:
        for engine, k, label in lines:
            x, y = series(sweep, engine, k, key)
            if x:
                ax.plot(x, y, 'o-', label=label)
        ax.set_xlabel('sensors (lambda in proportion)' if sweep == 'sensors' else 'lambda / 0.025 (5 sensors)')
        ax.set_ylabel(ylabel)
    ax = axes[1][1]
    for sweep, marker in (('sensors', 'o-'), ('lambda', 's--')):
        first = {}
        for r in rows:
            if r['sweep'] == sweep and r['engine'] == 'distributed':
                first[r['sensors'] if sweep == 'sensors' else r['lambda'] / BASE_RATE] = r   # the largest K
        x = sorted(first)
        what = 'sensors' if sweep == 'sensors' else 'lambda x, 5 sensors'
        ax.plot(x, [first[v]['a2a_bytes_per_step'] for v in x], marker, label=f'agent-to-agent ({what})')
        ax.plot(x, [first[v]['all_bytes_per_step'] for v in x], marker, label=f'all classes ({what})')
    ax.set_xlabel('sensors, or lambda / 0.025')
    ax.set_ylabel('bytes per step (evaluator meter)')
    for ax in axes.flat:
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f'cost growth, {rows[0]["algorithm"]} ({rows[0]["case"]})')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _value(text):
    """A CSV cell back as what it was written from: '' None, numbers as numbers, 'all' and names as text."""
    if text == '':
        return None
    if text in ('True', 'False'):
        return text == 'True'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--algorithm', default='parker')
    parser.add_argument('--case', default='known')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--steps', type=int, default=50, help='measured steps of a distributed run')
    parser.add_argument('--inprocess-steps', type=int, default=500, help='measured steps of an in-process run')
    parser.add_argument('--sensors', type=int, nargs='+', default=list(SENSORS))
    parser.add_argument('--lambda-x', type=int, nargs='+', default=list(LAMBDA_X))
    parser.add_argument('--k1-max', type=int, default=20, help='largest sensor count also run one process per agent')
    parser.add_argument('--all-max', type=int, default=20, help='largest sensor count also run all agents in one process')
    parser.add_argument('--agent-timeout', type=float, default=30.0)
    parser.add_argument('--out', default='docs')
    parser.add_argument('--inprocess-point', nargs=2, default=None, help=argparse.SUPPRESS)
    parser.add_argument('--replot', action='store_true', help='only draw the plot again from OUT/cost_growth.csv')
    args = parser.parse_args()
    if args.replot:
        with open(Path(args.out) / 'cost_growth.csv') as f:
            rows = [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(f)]
        plot(rows, Path(args.out) / 'img' / 'cost_growth.png')
        return
    if args.inprocess_point:
        n, rate = int(args.inprocess_point[0]), float(args.inprocess_point[1])
        print(json.dumps(inprocess_point(n, rate, args.algorithm, args.case, args.seed, args.steps)))
        return
    points = [('sensors', n, BASE_RATE * n / 5) for n in args.sensors]
    points += [('lambda', 5, BASE_RATE * x) for x in args.lambda_x if x != 1 or 5 not in args.sensors]
    rows = []
    with tempfile.TemporaryDirectory(prefix='mtd-cost-') as tmp:
        for sweep, n, rate in points:
            base = {'sweep': sweep, 'sensors': n, 'lambda': rate, 'algorithm': args.algorithm, 'case': args.case}
            got = inprocess(n, rate, args)
            rows.append({**base, 'engine': 'in-process', 'k': None, 'processes': 1, 'steps': args.inprocess_steps,
                         'steps_per_s': got['steps_per_s'], 'rss_mib': got['rss_mib'],
                         'a2a_bytes_per_step': got['a2a_bytes_per_step'], 'all_bytes_per_step': None,
                         'mean_targets': got['mean_targets'], 'equal_to_sim': None})
            print(f'# {sweep} {n} sensors, lambda {rate:g}, in-process: {got["steps_per_s"]:.1f} steps/s', flush=True)
            for k in groupings(n, sweep, args):
                got = distributed(n, rate, n if k == 'all' else k, args, tmp)
                rows.append({**base, 'engine': 'distributed', 'k': k, 'steps': args.steps, **got})
                print(f'# {sweep} {n} sensors, lambda {rate:g}, distributed K={k}: {got["steps_per_s"]:.1f} steps/s',
                      flush=True)
    # The 5-sensor point of the sensor sweep is lambda x 1 of the target sweep.
    rows += [dict(r, sweep='lambda') for r in rows if r['sweep'] == 'sensors' and r['sensors'] == 5 and r['k'] != 1]
    rows.sort(key=lambda r: (r['sweep'] != 'sensors', r['sensors'], r['lambda'], r['engine'] != 'in-process',
                             str(r['k'])))
    print()
    print(table(rows))
    for k in ('all', 10, 1):
        fit = slope(rows, k)
        if fit:
            print(f'memory per extra agent, K = {k}: {fit[0]:.1f} MiB (least squares over {fit[1]} sensor counts)')
    out = Path(args.out)
    with open(out / 'cost_growth.csv', 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=('algorithm', 'case') + COLUMNS, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, out / 'img' / 'cost_growth.png')
    print(f'wrote {out / "cost_growth.csv"} and {out / "img" / "cost_growth.png"}')


if __name__ == '__main__':
    main()
