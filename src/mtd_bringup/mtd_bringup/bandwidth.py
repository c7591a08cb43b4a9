"""`mtd bandwidth`: what agents send each other, against the targets in the area and the sensors.

The paper concludes (without measuring it) that Sukhatme-Jung's explicit
broadcast of target packets costs bandwidth that grows with the number of
targets, while the implicit cooperation of Krishna and Parker does not.
This sweep measures it. Targets are varied through the emission rate lambda
and the number of sources (2: the bundled `standard`, 4: `sources4`);
sensors through the number of start positions (the first n of `sensors7`,
whose first five are `standard`'s and whose obstacles are the same). Every
point is derived from the loaded bundled scenario with `dataclasses.replace`.

Bytes are agent-to-agent serialized CDR bytes (the 4-byte encapsulation
header included, no RTPS/UDP overhead), averaged over the measured steps
of a run, after the scenario's warm-up (which fills the area with targets
and sends nothing). `mean_targets` is the mean number of targets in the
area over the same steps.

Engines:
  * in-process (default): `mtd_core.engine.run_once`, which charges every
    peer message its exact CDR size (`RunResult.peer_bytes`).
  * `--distributed`: every point also runs through `mtd_bringup.launch.launch_run`
    (world, evaluator, one process per agent over DDS) and the figure is the
    evaluator's measured bandwidth (`summary['bandwidth']`, class
    'agent-to-agent'), what a raw subscription (and so `ros2 topic bw`) sees.
    Both engines' rows are written, so they can be compared: the same
    messages are sent, and the figures are equal (the in-process size counts
    the 4-byte padding Fast DDS gives every sample, and the evaluator meters
    every agent's last messages before it finishes). benchmarks/wire_check.py
    (in the tree at d1f2381) checked the evaluator's figure against a capture
    of the wire (docs/bandwidth.md).

Output: `OUT/bandwidth.csv` (one row per point and engine, columns
`CSV_COLUMNS`), `OUT/bandwidth.png`, and a table on stdout.
"""

import dataclasses
import functools
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, parse_scenario, scenario_yaml
from mtd_interfaces import topics

from .errors import UsageError
from .progress import Progress
from .report_format import missing_lines, short_lines, write_csv

ALGORITHMS = ('sj', 'krishna', 'parker')
RATES = (0.0125, 0.025, 0.05, 0.1)
SOURCE_SCENARIOS = {2: 'standard', 4: 'sources4'}
SENSOR_POOL = 'sensors7'
SENSORS = (3, 5, 7)
STEP_S = topics.STEP_NS / 1e9     # sim seconds per step
IN_PROCESS, DISTRIBUTED = 'in-process', 'distributed'
CSV_COLUMNS = ('algorithm', 'case', 'sources', 'emission_rate', 'sensors', 'runs', 'steps', 'mean_targets',
               'a2a_bytes_per_step', 'a2a_bytes_per_step_sd', 'a2a_bytes_per_sim_s', 'a2a_msgs_per_step',
               'a2a_bytes_per_msg', 'engine')
DEFAULT_RUNS, DEFAULT_DISTRIBUTED_RUNS, DEFAULT_STEPS = 4, 1, 500


# ---------------------------------------------------------------- scenarios

@functools.lru_cache(maxsize=None)
def make_scenario(sources, emission_rate, n_sensors):
    """The bundled scenario with `sources` sources, its lambda and sensor starts replaced."""
    if sources not in SOURCE_SCENARIOS:
        raise UsageError(f'--sources: {sources} is not one of {", ".join(map(str, SOURCE_SCENARIOS))}')
    base = load_scenario(SOURCE_SCENARIOS[sources])
    pool = load_scenario(SENSOR_POOL)
    if not 1 <= n_sensors <= pool.n_sensors:
        raise UsageError(f'--sensors: {n_sensors} is not in 1 .. {pool.n_sensors}')
    if pool.sensors[:base.n_sensors] != base.sensors or not np.array_equal(pool.obstacles, base.obstacles):
        raise UsageError(f'{SENSOR_POOL} no longer extends {base.name} (same first sensors and obstacles)')
    scenario = dataclasses.replace(base, name=f'{base.name}-lambda{emission_rate:g}-sensors{n_sensors}',
                                   sensors=pool.sensors[:n_sensors], emission_rate=float(emission_rate))
    scenario = dataclasses.replace(scenario, text=scenario_yaml(
        scenario, 'mtd bandwidth point derived from a bundled scenario'))
    back = parse_scenario(scenario.text, scenario.name)
    if not (back.sensors == scenario.sensors and np.array_equal(back.obstacles, scenario.obstacles)
            and back.emission_rate == scenario.emission_rate and back.sources == scenario.sources):
        raise RuntimeError(f'{scenario.name}: its YAML does not parse back to the same scenario')
    return scenario


# ---------------------------------------------------------------- one run

def inprocess_run(scenario, case, algorithm, seed, run, steps):
    """Agent-to-agent traffic of one in-process run over its measured `steps`."""
    messages = [0]

    def count(snapshot, commands, outbox):
        messages[0] += len(outbox)

    result = run_once(scenario, case, algorithm, seed, run, steps=steps, on_step=count)
    return {'steps': steps, 'bytes': int(result.peer_bytes.sum()), 'messages': messages[0],
            'mean_targets': float(result.counts.sum(axis=1).mean()), 'counts': result.counts}


def distributed_run(scenario, case, algorithm, seed, run, steps, workdir, agent_timeout=5.0, timeout=None,
                    on_start=None):
    """The same run through `launch_run`; traffic as the evaluator metered it."""
    from .launch import launch_run
    from .processes import LaunchError
    path = Path(workdir) / f'{scenario.name}.yaml'
    path.write_text(scenario.text, encoding='utf-8')
    summary = launch_run(scenario, str(path.resolve()), case, algorithm, seed, run, steps, scenario.warmup, None,
                         agent_timeout=agent_timeout, timeout=timeout, on_start=on_start)
    if not summary['complete'] or summary['dead']:
        raise LaunchError(f'{scenario.name} {algorithm} run {run}: incomplete run (dead sensors {summary["dead"]})')
    if summary.get('missing') or summary.get('short'):
        raise LaunchError(f'{scenario.name} {algorithm} run {run}: {(missing_lines(summary) + short_lines(summary))[0]}')
    rows = [r for r in summary['bandwidth'] if r['class'] == topics.AGENT_TO_AGENT]
    counts = np.array(summary['counts'], dtype=np.int64).reshape(-1, scenario.n_sensors + 1)
    return {'steps': steps, 'bytes': int(sum(r['bytes'] for r in rows)),
            'messages': int(sum(r['messages'] for r in rows)),
            'bytes_per_step': float(sum(r['bytes_per_step'] for r in rows)),
            'mean_targets': float(counts.sum(axis=1).mean()), 'counts': counts,
            'dropped_messages': sum(row['count'] for row in summary['dropped']), 'rows': rows}


def _inprocess_task(task):
    algorithm, sources, rate, sensors, run, case, seed, steps = task
    scenario = make_scenario(sources, rate, sensors)
    out = inprocess_run(scenario, case, algorithm, seed, run, steps)
    del out['counts']
    return task, out


# ---------------------------------------------------------------- sweep

def point_row(point, runs, case, steps, engine):
    """One CSV row from the runs of one (algorithm, sources, rate, sensors) point."""
    algorithm, sources, rate, sensors = point
    per_step = np.array([r['bytes'] / r['steps'] for r in runs])
    total_steps = sum(r['steps'] for r in runs)
    total_bytes = sum(r['bytes'] for r in runs)
    total_msgs = sum(r['messages'] for r in runs)
    return {'algorithm': algorithm, 'case': case, 'sources': sources, 'emission_rate': rate, 'sensors': sensors,
            'runs': len(runs), 'steps': steps,
            'mean_targets': float(np.mean([r['mean_targets'] for r in runs])),
            'a2a_bytes_per_step': total_bytes / total_steps,
            'a2a_bytes_per_step_sd': float(per_step.std(ddof=1)) if len(runs) > 1 else 0.0,
            'a2a_bytes_per_sim_s': total_bytes / (total_steps * STEP_S),
            'a2a_msgs_per_step': total_msgs / total_steps,
            'a2a_bytes_per_msg': total_bytes / total_msgs if total_msgs else 0.0,
            'engine': engine}


def sweep(points, runs, steps, seed=1, case='known', jobs=1, progress=None, scheduler=None):
    """In-process rows for every point; `progress()` is called after each run.

    With more than one job, or a `scheduler`, the runs are Dask tasks, on a
    LocalCluster of `jobs` workers or on that scheduler's cluster, as in
    `mtd experiments`; a run is deterministic, so the rows do not depend on
    where or in which order the runs were made.
    """
    tasks = [(a, so, r, se, run, case, seed, steps) for (a, so, r, se) in points for run in range(runs)]
    for p in {t[1:4] for t in tasks}:
        make_scenario(*p)                       # fail early
    results = {}
    if scheduler or (jobs > 1 and len(tasks) > 1):
        from distributed import as_completed

        from .experiments import dask_client
        with dask_client(scheduler, jobs) as client:
            futures = [client.submit(_inprocess_task, task, pure=False) for task in tasks]
            for future, result in as_completed(futures, client.loop, with_results=True, raise_errors=False):
                if future.status == 'error':
                    raise result[1] if isinstance(result, tuple) else result    # (type, exception, traceback)
                task, out = result
                results[task] = out
                if progress:
                    progress()
    else:
        for task in tasks:
            results[task] = _inprocess_task(task)[1]
            if progress:
                progress()
    return [point_row(p, [results[(*p, run, case, seed, steps)] for run in range(runs)], case, steps, IN_PROCESS)
            for p in points]


def distributed_sweep(points, runs, steps, seed=1, case='known', agent_timeout=5.0, progress=None):
    rows = []
    with tempfile.TemporaryDirectory(prefix='mtd-bandwidth-') as tmp:
        for algorithm, sources, rate, sensors in points:
            scenario = make_scenario(sources, rate, sensors)
            outs = []
            for run in range(runs):
                outs.append(distributed_run(scenario, case, algorithm, seed, run, steps, tmp, agent_timeout))
                if progress:
                    progress()
            rows.append(point_row((algorithm, sources, rate, sensors), outs, case, steps, DISTRIBUTED))
    return rows


# ---------------------------------------------------------------- reporting

def table(rows, distributed=False):
    """A fixed-width table, one line per point; with both engines, side by side."""
    inproc = [r for r in rows if r['engine'] == IN_PROCESS]
    dist = {_point(r): r for r in rows if r['engine'] == DISTRIBUTED}
    head = (f'{"algorithm":<9} {"sensors":>7} {"sources":>7} {"lambda":>7} {"targets":>8} {"B/step":>9} '
            f'{"± sd":>7} {"B/sim-s":>9} {"msg/step":>8} {"B/msg":>7}')
    if distributed:
        head += f' {"dist B/step":>11} {"dist msg/step":>13} {"equal":>5}'
    lines = [head, '-' * len(head)]
    last = None
    for r in sorted(inproc, key=lambda r: (ALGORITHMS.index(r['algorithm']) if r['algorithm'] in ALGORITHMS else 99,
                                           r['algorithm'], r['sensors'], r['sources'], r['emission_rate'])):
        if last is not None and last != r['algorithm']:
            lines.append('')
        last = r['algorithm']
        line = (f'{r["algorithm"]:<9} {r["sensors"]:>7} {r["sources"]:>7} {r["emission_rate"]:>7g} '
                f'{r["mean_targets"]:>8.2f} {r["a2a_bytes_per_step"]:>9.1f} {r["a2a_bytes_per_step_sd"]:>7.1f} '
                f'{r["a2a_bytes_per_sim_s"]:>9.0f} {r["a2a_msgs_per_step"]:>8.2f} {r["a2a_bytes_per_msg"]:>7.1f}')
        if distributed:
            d = dist.get(_point(r))
            if d is None:
                line += f' {"-":>11} {"-":>13} {"-":>5}'
            else:
                same = d['a2a_bytes_per_step'] == r['a2a_bytes_per_step'] and d['runs'] == r['runs']
                line += (f' {d["a2a_bytes_per_step"]:>11.1f} {d["a2a_msgs_per_step"]:>13.3f} '
                         f'{"yes" if same else "NO":>5}')
        lines.append(line)
    return '\n'.join(lines)


def _point(r):
    return r['algorithm'], r['sources'], r['emission_rate'], r['sensors']


def findings(rows):
    """What the data says about the paper's claim, in a few computed lines."""
    from mtd_core.packets import pointcloud2_cdr_size
    rows = [r for r in rows if r['engine'] == IN_PROCESS]
    out, fits = [], {}
    for algorithm in sorted({r['algorithm'] for r in rows}, key=lambda a: (a not in ALGORITHMS, a)):
        for sensors in sorted({r['sensors'] for r in rows}):
            sub = [r for r in rows if r['algorithm'] == algorithm and r['sensors'] == sensors]
            if len(sub) < 2:
                continue
            x = np.array([r['mean_targets'] for r in sub])
            y = np.array([r['a2a_bytes_per_step'] for r in sub])
            flat = bool(np.ptp(y) == 0)
            slope, icpt = (0.0, float(y[0])) if flat or np.ptp(x) == 0 else map(float, np.polyfit(x, y, 1))
            fits[(algorithm, sensors)] = (flat, slope, icpt, float(x.min()), float(x.max()))
            lo, hi = sub[int(x.argmin())], sub[int(x.argmax())]
            verdict = ('exactly flat: independent of the targets' if flat else
                       f'{slope:+.2f} B/step per target in the area, linear fit')
            out.append(f'  {algorithm:<8} {sensors} sensors: {lo["a2a_bytes_per_step"]:.0f} B/step at '
                       f'{lo["mean_targets"]:.1f} targets -> {hi["a2a_bytes_per_step"]:.0f} at '
                       f'{hi["mean_targets"]:.1f} targets ({verdict})')
    if not out:
        out.append('  (needs at least two points per algorithm and sensor count)')
    head = pointcloud2_cdr_size(1)
    for (algorithm, sensors), (flat, slope, icpt, xmin, xmax) in sorted(fits.items()):
        if algorithm != 'sj' or flat:
            continue
        top = max((r for r in rows if r['algorithm'] == 'sj' and r['sensors'] == sensors),
                  key=lambda r: r['mean_targets'])
        rows_per_step = (top['a2a_bytes_per_step'] - top['a2a_msgs_per_step'] * head) / 40
        out.append(f'  sj {sensors} sensors: at {top["mean_targets"]:.1f} targets in the area it sends '
                   f'{rows_per_step:.1f} target rows (40 B each) per step on top of one {head} B message '
                   f'(header and sender row) per sensor: a sensor reports only the targets in its own view')
        krishna = fits.get(('krishna', sensors))
        if krishna and krishna[0] and slope > 0 and krishna[2] > icpt:
            cross = (krishna[2] - icpt) / slope
            where = 'beyond every point measured' if cross > xmax else 'within the range measured'
            out.append(f'  sj {sensors} sensors: would cost as much as krishna ({krishna[2]:.0f} B/step) at about '
                       f'{cross:.0f} targets in the area ({where}; extrapolated linearly)')
    return '\n'.join(out)


def plot(rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from .plots import COLORS
    dist = [r for r in rows if r['engine'] == DISTRIBUTED]
    rows = [r for r in rows if r['engine'] == IN_PROCESS]
    algorithms = sorted({r['algorithm'] for r in rows}, key=lambda a: (a not in ALGORITHMS, a))
    sensors = sorted({r['sensors'] for r in rows})
    styles = ['-', '--', ':', '-.']
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 6))
    for algorithm in algorithms:
        color = COLORS.get(algorithm)
        for i, n in enumerate(sensors):
            sub = sorted((r for r in rows if r['algorithm'] == algorithm and r['sensors'] == n),
                         key=lambda r: r['mean_targets'])
            if not sub:
                continue
            ax1.errorbar([r['mean_targets'] for r in sub], [r['a2a_bytes_per_step'] for r in sub],
                         yerr=[r['a2a_bytes_per_step_sd'] for r in sub], fmt='o', ls=styles[i % len(styles)],
                         color=color, ms=4, capsize=2, label=f'{algorithm}, {n} sensors')
        rates = sorted({r['emission_rate'] for r in rows})
        sources = sorted({r['sources'] for r in rows})
        for j, (rate, so) in enumerate(dict.fromkeys([(rates[0], sources[0]), (rates[-1], sources[-1])])):
            sub = sorted((r for r in rows if r['algorithm'] == algorithm and r['emission_rate'] == rate
                          and r['sources'] == so), key=lambda r: r['sensors'])
            if sub:
                ax2.plot([r['sensors'] for r in sub], [r['a2a_bytes_per_step'] for r in sub], marker='o',
                         ls=styles[j], color=color, label=f'{algorithm}, {so} sources, λ={rate:g}')
    if dist:
        ax1.scatter([r['mean_targets'] for r in dist], [r['a2a_bytes_per_step'] for r in dist], marker='x', s=40,
                    color='black', zorder=5, label='distributed (evaluator-metered)')
    ax1.set_xlabel('mean number of targets in the area')
    ax1.set_ylabel('agent-to-agent CDR bytes per step')
    ax1.set_title('(a) against the targets (λ and 2/4 sources varied)', fontsize=10)
    ax1.legend(fontsize=7, ncol=3, loc='upper center', bbox_to_anchor=(0.5, -0.14))
    ax1.set_ylim(bottom=0)
    ax2.set_xlabel('number of sensors')
    ax2.set_ylabel('agent-to-agent CDR bytes per step')
    ax2.set_title('(b) against the sensors (fewest and most targets)', fontsize=10)
    ax2.set_xticks(sensors)
    ax2.legend(fontsize=7, ncol=2, loc='upper center', bbox_to_anchor=(0.5, -0.14))
    ax2.set_ylim(bottom=0)
    steps = rows[0]['steps'] if rows else 0
    runs = rows[0]['runs'] if rows else 0
    fig.suptitle(f'Bandwidth between agents (serialized CDR bytes, in-process engine; {runs} runs x {steps} steps '
                 f'per point, {rows[0]["case"] if rows else ""} case)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------- command line

def main(args):
    from .experiments import local_cores
    from .launch import _raise_interrupt
    from .processes import LaunchError
    if args.scheduler and args.jobs:
        raise UsageError("--jobs sizes the local cluster; with --scheduler the cluster's own workers run the runs")
    runs = args.runs or (DEFAULT_DISTRIBUTED_RUNS if args.distributed else DEFAULT_RUNS)
    algorithms = list(dict.fromkeys(args.algorithms))
    points = [(a, so, r, se) for a in algorithms for se in dict.fromkeys(args.sensors)
              for so in dict.fromkeys(args.sources) for r in dict.fromkeys(args.rates)]
    for p in {pt[1:] for pt in points}:
        make_scenario(*p)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f'--out {out}: cannot create the folder: {exc.strerror}') from None
    jobs = args.jobs or local_cores()
    total = len(points) * runs
    where = f'on the Dask cluster at {args.scheduler}' if args.scheduler else f'in-process on {jobs} workers'
    print(f'mtd bandwidth: {len(points)} points x {runs} runs x {args.steps} steps, {args.case} case, '
          f'{where}' + (', then each run over DDS' if args.distributed else ''), file=sys.stderr)
    with Progress(total, label='bandwidth in-process') as bar:
        rows = sweep(points, runs, args.steps, args.seed, args.case, jobs, progress=bar.advance,
                     scheduler=args.scheduler)
    if args.distributed:
        signal.signal(signal.SIGTERM, _raise_interrupt)
        with Progress(total, label='bandwidth distributed') as bar:
            try:
                rows += distributed_sweep(points, runs, args.steps, args.seed, args.case, args.agent_timeout,
                                          progress=bar.advance)
            except LaunchError as exc:
                write_csv(rows, CSV_COLUMNS, out / 'bandwidth.csv', '.6g')
                print(f'mtd bandwidth: error: {exc}', file=sys.stderr)
                return 1
    write_csv(rows, CSV_COLUMNS, out / 'bandwidth.csv', '.6g')
    plot(rows, out / 'bandwidth.png')
    print(f'Agent-to-agent bandwidth: serialized CDR bytes per step, {runs} runs x '
          f'{args.steps} steps per point, {args.case} case, seed {args.seed}; one step = {STEP_S} sim-s')
    print(table(rows, args.distributed))
    print()
    print('What the data shows (in-process):')
    print(findings(rows))
    if args.distributed:
        pairs = [(r, d) for r in rows if r['engine'] == IN_PROCESS
                 for d in rows if d['engine'] == DISTRIBUTED and _point(d) == _point(r)]
        same = sum(r['a2a_bytes_per_step'] == d['a2a_bytes_per_step'] for r, d in pairs)
        print(f'  distributed (evaluator-metered) bytes equal the in-process bytes at {same} of {len(pairs)} points')
        sent = sum(r['a2a_msgs_per_step'] * r['steps'] * r['runs'] for r, _ in pairs)
        heard = sum(d['a2a_msgs_per_step'] * d['steps'] * d['runs'] for _, d in pairs)
        size = [d['a2a_bytes_per_msg'] - r['a2a_bytes_per_msg'] for r, d in pairs if d['a2a_bytes_per_msg']]
        print(f'  the evaluator metered {heard:.0f} of the {sent:.0f} peer messages sent; its messages are '
              f'{np.mean(size) if size else 0:+.2f} B each on average against the in-process CDR size')
    print(f'wrote {out}/bandwidth.csv and {out}/bandwidth.png')
    return 0
