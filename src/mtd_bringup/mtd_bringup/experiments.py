"""`mtd experiments`: the paper's grid, every config x case x algorithm x run, on every core.

Each finished run is appended to `OUT/runs.jsonl` at once, so an
interrupted grid resumes where it stopped; `OUT/grid.json` pins the grid's
parameters so a resume never mixes runs of different settings. At the end
the tables (CSV and Markdown) and the plots are written from all runs.

`--set KEY=V1,V2 ...` sweeps model choices: the grid is run once for every
combination of the values, each a scenario field overridden in every config
(`scenario.with_overrides`), on the same seeds, so the points differ only in
the choice. The table then has a column per key, and `sweep.png` plots k0
and k1 against the points.

Every run is a Dask task: on a `LocalCluster` of this machine by default, on
an existing cluster with `--scheduler tcp://HOST:PORT`. A run is a pure
function of its parameters and its scenario's text, and the tables are built
from the runs sorted by key, so any number of workers finishing in any order
writes the same tables.
"""

import contextlib
import functools
import hashlib
import itertools
import json
import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np
import yaml

from mtd_core import metrics, mobile_ceiling
from mtd_core.algorithms import PAPER_ALGORITHMS, REGISTRY, AlgorithmError
from mtd_core.checks import TRACK_MEMORY
from mtd_core.engine import run_once, target_track
from mtd_core.scenario import CASES, check_algorithm, load_scenario, parse_scenario, with_overrides
from mtd_core.world import targets_fingerprint

from . import comparison
from .coverage import ceiling_row
from .errors import UsageError, one_line
from .progress import Progress
from .report_format import NO_INTERVAL, k_columns, plus_minus, runs_text, write_csv

CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')
BASELINES = ('random', 'stationary', 'local')
LABELS = {'krishna': 'Krishna', 'parker': 'Parker', 'sj': 'SJ', 'random': 'Random',
          'stationary': 'Stationary', 'local': 'Local'}
CSV_COLUMNS = ('config', 'case', 'algorithm', 'runs', 'steps', 'k0', 'k1', 'k2', 'k3', 'k4plus', 'k1_ci95', 'A',
               'static_to_mobile')
#: The mobile ceiling's runs in the grid (`--ceiling`): a task of its own, on the runs' seeds and targets.
MOBILE = 'mobile_ceiling'
SWEEP_COLUMNS = ('k0_ci95',)
#: Seconds `--scheduler` has to answer: an address nothing listens on is one line, not a hang.
CONNECT_TIMEOUT = 10
#: Failed runs named one by one; a broken worker install fails every run, and one line each would bury the cause.
FAILURES_SHOWN = 5


def _algorithm_order(name):
    """The bundled algorithms in the paper's order, then plugins by name."""
    return (list(LABELS).index(name), '') if name in LABELS else (len(LABELS), name)


def parse_sets(specs):
    """[(key, [value, ...])] of `--set KEY=V1,V2` texts; each value is read as YAML (60, 0.5, true, circle).

    Commas inside brackets or braces belong to the value: `fov={shape: circle, radius: 60}`.
    """
    out = []
    for spec in specs or ():
        key, sep, text = spec.partition('=')
        key = key.strip()
        if not sep or not key or not text.strip():
            raise UsageError(f'--set {spec}: must be KEY=VALUE[,VALUE...]')
        if key in (k for k, _ in out):
            raise UsageError(f'--set {key}: given twice')
        try:
            values = [yaml.safe_load(v) for v in _split_values(text)]
        except yaml.YAMLError:
            raise UsageError(f'--set {spec}: a value is not a YAML scalar or mapping') from None
        if any(v is None for v in values):
            raise UsageError(f'--set {spec}: has an empty value')
        out.append((key, values))
    return out


def _split_values(text):
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in '[{'
        depth -= ch in ']}'
        if ch == ',' and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    return parts + [text[start:]]


def sweep_points(sets):
    """Every combination of the values of `sets`, as dicts of overrides; one empty point without sets."""
    keys = [k for k, _ in sets]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in sets))]


def point_label(point):
    return ', '.join(f'{k}={json.dumps(v) if not isinstance(v, str) else v}' for k, v in point.items())


@functools.lru_cache(maxsize=None)
def _scenario(config, point_json='{}', text=None):
    """A worker runs many runs of each config and point: parse (and draw its obstacles) once.

    With `text` (a task's), the scenario is the client's YAML, not whatever the worker has installed under that name.
    """
    base = load_scenario(config) if text is None else parse_scenario(text, config)
    return with_overrides(base, json.loads(point_json))


def track_of(task, text):
    """What a run's targets depend on: the scenario's targets_fingerprint, case, run index, seed, steps and warm-up.

    Runs that share it see the same targets whatever their algorithm, FOV or
    sensors (all the paper's configs but obstacles8, no_obstacles and sources4,
    and every point of a sweep over sensor or algorithm parameters): they share one TargetTrack.
    """
    config, point_json, case, _, run, seed, steps, warmup = task
    scenario = _scenario(config, point_json, text)
    return (targets_fingerprint(scenario), case, run, seed, scenario.steps if steps is None else steps,
            scenario.warmup if warmup is None else warmup)


def track_task(task, text):
    """The TargetTrack of `task`'s run, a Dask task whose result every run of the same track_of takes.

    None (each run then steps its own targets) when it would hold more than TRACK_MEMORY.
    """
    config, point_json, case, _, run, seed, steps, warmup = task
    return target_track(_scenario(config, point_json, text), case, seed, run, steps, warmup, max_bytes=TRACK_MEMORY)


def run_task(task, text, track=None):
    """One run of the grid, a Dask task; importable by name, so a worker needs only the project installed."""
    config, point_json, case, algorithm, run, seed, steps, warmup = task
    scenario = _scenario(config, point_json, text)
    if algorithm == MOBILE:       # steps its own targets: it reads each target's wall, which a track does not hold
        result = mobile_ceiling.run_once(scenario, case, seed, run, steps, warmup)
    else:
        try:
            result = run_once(scenario, case, algorithm, seed, run, steps, warmup, track=track)
        except AlgorithmError as exc:
            return {'failed': str(exc)}       # a plugin's failure is the run's result, not a worker's traceback
    s = result.summary()
    row = {'config': config, 'case': case, 'algorithm': algorithm, 'run': run,
           'fractions': [float(f) for f in s.fractions], 'steps': s.steps, 'empty_steps': s.empty_steps,
           'A': s.A, 'A_norm': s.A_norm, 'peer_bytes_per_step': float(result.peer_bytes.mean())}
    if point_json != '{}':
        row['set'] = json.loads(point_json)
    return row


def task_key(task, text):
    """The Dask key of a run: the same parameters and scenario always name the same run, on any cluster."""
    config, _, case, algorithm, run = task[:5]
    digest = hashlib.sha256(json.dumps([task, text]).encode()).hexdigest()[:16]
    return f'mtd-run-{config}-{case}-{algorithm}-{run}-{digest}'


def track_key(group):
    """The Dask key of the TargetTrack of `group` (track_of)."""
    _, case, run = group[:3]
    return f'mtd-track-{case}-{run}-{hashlib.sha256(json.dumps(group).encode()).hexdigest()[:16]}'


def local_cores():
    """The cores this process may use (taskset, a container's cpuset), not all the machine has."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@contextlib.contextmanager
def dask_client(scheduler=None, jobs=None):
    """A Client of the cluster at `scheduler`, or of a fresh LocalCluster of `jobs` single-threaded processes."""
    import logging

    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except OSError as exc:
            raise UsageError(f'--scheduler {scheduler}: cannot connect: {exc}') from None
        with client:
            yield client
        return
    # Workers forked from one server that imported Dask and numpy start in a fraction of the time of each
    # importing them itself (spawn, Dask's default): seconds on a small grid.
    with dask.config.set({'distributed.worker.multiprocessing-method': 'forkserver'}), ctrl_c_deferred() as release:
        start_forkserver_deaf_to_ctrl_c()
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, preload=['mtd_bringup.dask_worker'])
        with cluster, Client(cluster, set_as_default=False) as client:
            release()
            try:
                yield client
            except BaseException:
                # Interrupted, the cluster closes under the client's pending gathers, and Tornado logged each with
                # a traceback after the one line the user is owed.
                logging.getLogger('tornado.application').setLevel(logging.CRITICAL)
                raise


def start_forkserver_deaf_to_ctrl_c():
    """Start the server the workers fork from with SIGINT blocked, which it and the workers inherit.

    A Ctrl-C reaches every process of the terminal's group: it broke the server's imports with a traceback, and
    each worker's run with another. The cluster's close stops the workers; the server goes when this process does.
    Blocked, not ignored: a Ctrl-C meanwhile waits for this thread.
    """
    from multiprocessing import forkserver, resource_tracker

    from distributed.utils import get_mp_context
    get_mp_context()                        # sets the server's preloaded modules, as Dask would
    resource_tracker.ensure_running()       # first: it blocks SIGINT for itself, then unblocks it in this thread
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def ctrl_c_deferred():
    """Keep a Ctrl-C from interrupting what runs until `release()`, which raises it then: a half-made cluster cannot close.

    Interrupted inside LocalCluster(), Dask's exit hook tried to close a cluster still starting, with a traceback.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None          # only the main thread hears SIGINT, and only it may set a handler
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *_: caught.append(True))

    def release():
        signal.signal(signal.SIGINT, previous)
        if caught:
            caught.clear()
            raise KeyboardInterrupt

    try:
        yield release
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_name(task):
    config, point_json, case, algorithm, run = task[:5]
    point = json.loads(point_json)
    return f'{config}{f" ({point_label(point)})" if point else ""} {case} {algorithm} run {run}'


def run_grid(client, tasks, texts, log, done, bar):
    """Run `tasks` on `client`'s cluster, each row appended to `log` as it arrives; the failed tasks and their errors.

    A run whose worker is lost is run again on another (the scheduler's `allowed-failures`, 3 losses of the same run
    by default, bounds it); a run that raises is reported, not retried: the same parameters would raise again.
    """
    from distributed import as_completed
    by_key = {task_key(task, texts[task[0]]): task for task in tasks}
    # The runs that see the same targets (track_of) take them from one task that computes them for all.
    # Each track is submitted just before its runs, so they outrank the next track and it is not held long.
    groups = {}
    for key, task in by_key.items():
        groups.setdefault(track_of(task, texts[task[0]]), []).append((key, task))
    futures = []
    for group, members in groups.items():
        track = None
        if len(members) > 1:
            first = members[0][1]
            track = client.submit(track_task, first, texts[first[0]], key=track_key(group), retries=0)
        futures += [client.submit(run_task, task, texts[task[0]], track, key=key, retries=0) for key, task in members]
    completed = as_completed(futures, client.loop, with_results=True, raise_errors=False)
    failed = []
    for future, result in completed:
        if future.status == 'error' or 'failed' in result:
            task = by_key[future.key]
            if future.status == 'error':
                error = result[1] if isinstance(result, tuple) else result    # (type, exception, traceback)
                result = f'{type(error).__name__}: {error}'
            else:
                result = result['failed']
            failed.append((task, result))
            if len(failed) <= FAILURES_SHOWN:
                print(f'{chr(10) if bar.enabled else ""}mtd experiments: {_run_name(task)} failed: '
                      f'{one_line(result)}', file=sys.stderr)
        else:
            log.write(json.dumps(result) + '\n')
            log.flush()
            done[_key(result)] = result
        future.release()        # stored: the cluster may forget it, and a worker lost later is not asked to redo it
        bar.advance()
    return failed


def _point_json(point):
    return json.dumps(point, sort_keys=True)


def _key(row):
    return row['config'], _point_json(row.get('set', {})), row['case'], row['algorithm'], row['run']


def load_done(out, params):
    """The runs of `out` already done, keyed by _key; refuses a folder of a grid with other parameters."""
    manifest = out / 'grid.json'
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old != params:
            raise UsageError(f'{out} holds a grid made with other settings ({old}); use another --out')
    done = {}
    path = out / 'runs.jsonl'
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
                done[_key(row)] = row
            except (ValueError, KeyError):
                continue          # a line cut short by an interrupted write
    return done


def open_log(out, params):
    """OUT/runs.jsonl to append to, OUT/grid.json pinning `params`; written only once the runs can start."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / 'grid.json'
    if not manifest.exists():
        manifest.write_text(json.dumps(params, indent=1))
    path = out / 'runs.jsonl'
    with open(path, 'ab') as log:
        if log.tell():
            with open(path, 'rb') as f:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b'\n':
                    log.write(b'\n')     # end a line cut short, so the next run is not glued onto it
    return open(path, 'a')


def aggregate_rows(done, configs, cases, algorithms, points=({},)):
    rows = []
    for config in configs:
        for point in points:
            for case in cases:
                for algorithm in algorithms:
                    cell = (config, _point_json(point), case, algorithm)
                    runs = [r for k, r in sorted(done.items()) if k[:4] == cell]
                    if not runs:
                        continue
                    agg = metrics.aggregate([metrics.RunSummary(np.array(r['fractions']), r['steps'],
                                                                r['empty_steps'], r['A'], r['A_norm']) for r in runs])
                    rows.append({'config': config, **point, 'set': point, 'case': case, 'algorithm': algorithm,
                                 'runs': agg.runs, 'steps': agg.steps, **k_columns(agg.k),
                                 'k1_ci95': float(agg.ci95[1]),
                                 'k0_ci95': float(agg.ci95[0]), 'ci95': [float(c) for c in agg.ci95], 'A': agg.A,
                                 'peer_bytes_per_step': float(np.mean([r['peer_bytes_per_step'] for r in runs]))})
    return rows


def ceiling_rows(configs, points, cases):
    """{(config, point json, case): the ceiling row} (mtd ceiling), one reference per table."""
    out = {}
    with Progress(len(configs) * len(points) * len(cases), label='ceiling') as bar:
        for config in configs:
            for point in points:
                for case in cases:
                    out[config, _point_json(point), case] = ceiling_row(_scenario(config, _point_json(point)), case)
                    bar.advance()
    return out


def add_static_to_mobile(rows, ceilings):
    """Each algorithm row's `static_to_mobile`: (its seen - the static ceiling's) / (the mobile ceiling's - the static's).

    0 is the best static placement, 1 the mobile ceiling; '' where a ceiling is missing or the two are equal.
    """
    mobile = {(r['config'], _point_json(r['set']), r['case']): 1.0 - r['k0'] for r in rows if r['algorithm'] == MOBILE}
    for r in rows:
        key = (r['config'], _point_json(r['set']), r['case'])
        static = (ceilings or {}).get(key)
        r['static_to_mobile'] = ''
        if r['algorithm'] != MOBILE and static is not None and key in mobile:
            low, high = 1.0 - static['k0'], mobile[key]
            if high != low:
                r['static_to_mobile'] = (1.0 - r['k0'] - low) / (high - low)
    return rows


def markdown_tables(rows, configs, ceilings=None):
    titles = {'standard': 'Table 2(a): standard test case (5 sensors, 5 obstacles, 2 sources, FOV 60)',
              'fov75': 'Table 2(b): FOV increased to 75', 'fov30': 'Table 2(c): FOV decreased to 30',
              'sensors7': 'Table 2(d): 7 sensors', 'obstacles8': 'Table 2(e): 8 obstacles',
              'no_obstacles': 'Table 2(f): no obstacles', 'sources4': 'Table 2(g): 4 target sources'}
    out = []
    groups = dict.fromkeys((r['config'], _point_json(r.get('set', {}))) for r in rows)
    for config, point_json in [(c, p) for c in configs for c2, p in groups if c2 == c]:
        sub = [r for r in rows if r['config'] == config and _point_json(r.get('set', {})) == point_json]
        runs, steps = sub[0]['runs'], sub[0]['steps']
        point = json.loads(point_json)
        title = titles.get(config, config) + (f' with {point_label(point)}' if point else '')
        out += [f'### {title}', '',
                f'{runs_text(runs)} x {steps} measured steps; fraction of targets seen by exactly k sensors; '
                + ('± is the 95% interval of k = 1.' if runs > 1 else f'{NO_INTERVAL} or more (--runs).'), '',
                '| Algorithm | k = 0 | k = 1 | k = 2 | k = 3 | k ≥ 4 | A |' + (' static → mobile |' if ceilings else ''),
                '|---|---|---|---|---|---|---|' + ('---|' if ceilings else '')]
        algorithm_rows = [r for r in sub if r['algorithm'] != MOBILE]
        for r in sorted(algorithm_rows, key=lambda r: (r['case'], _algorithm_order(r['algorithm']))):
            label = f"{LABELS.get(r['algorithm'], r['algorithm'])} ({r['case'][0].upper()})"
            way = r.get('static_to_mobile', '')
            out.append(f"| {label} | {r['k0']:.3f} | **{r['k1']:.3f}**{plus_minus(r['k1_ci95'])} | {r['k2']:.3f} | "
                       f"{r['k3']:.3f} | {r['k4plus']:.3f} | {r['A']:.2f} |"
                       + (f' {way:.2f} |' if way != '' else ' |' if ceilings else ''))
        for case in dict.fromkeys(r['case'] for r in sub):
            c = (ceilings or {}).get((config, point_json, case))
            if c is not None:
                out.append(f"| *static ceiling* ({case[0].upper()}) | {c['k0']:.3f} | {c['k1']:.3f} | "
                           f"{c['k2']:.3f} | {c['k3']:.3f} | {c['k4plus']:.3f} | | 0 |")
            m = next((r for r in sub if r['algorithm'] == MOBILE and r['case'] == case), None)
            if m is not None:
                out.append(f"| *mobile ceiling* ({case[0].upper()}) | {m['k0']:.3f} | {m['k1']:.3f}"
                           f"{plus_minus(m['k1_ci95'])} | {m['k2']:.3f} | "
                           f"{m['k3']:.3f} | {m['k4plus']:.3f} | {m['A']:.2f} | 1 |")
        if ceilings:
            out += ['', '*static ceiling*: the best static placement of the sensors (greedy, line of sight, '
                    'on the targets of the case; `mtd ceiling`): the fraction it sees is 1 - k0. '
                    '*mobile ceiling*: a central planner that knows every target and moves the sensors by the '
                    "world's rules, on the same runs' targets (`mtd ceiling --mobile`). "
                    'static → mobile: how far each algorithm gets from the one (0) to the other (1), in seen fraction.']
        out.append('')
    return '\n'.join(out)


def write_comparisons(rows, configs, points, paper, out):
    """OUT/ranking.md: the paper's three claims in every config; with `paper`, OUT/paper.md: its table beside ours."""
    ranking = comparison.ranking_table(rows, configs, label=lambda r: point_label(r['set']))
    (out / 'ranking.md').write_text(ranking + '\n')
    print(ranking)
    if paper is None:
        return
    sections = []
    for point in points:
        sub = [r for r in rows if r['config'] == 'standard' and r['set'] == point]
        if not sub:
            continue
        table, mae, n = comparison.paper_comparison(sub, paper)
        title = f'standard ({point_label(point)})' if point else 'standard'
        sections += [f'### {title}: MAE {mae:.3f} over {n} numbers', '', table, '']
        print(f'paper comparison, {title}: MAE {mae:.3f} over {n} numbers')
    (out / 'paper.md').write_text('\n'.join(sections))


def main(args):
    scheduler = getattr(args, 'scheduler', None)
    if scheduler and args.jobs:
        raise UsageError("--jobs sizes the local cluster; with --scheduler the cluster's own workers run the runs")
    algorithms = list(args.algorithms or PAPER_ALGORITHMS)
    if args.baselines:
        algorithms += [b for b in BASELINES if b not in algorithms]
    for a in algorithms:
        try:
            REGISTRY.get_class(a)
        except AlgorithmError as exc:
            raise UsageError(str(exc)) from None
    configs = list(args.configs or CONFIGS)
    scenarios = {c: load_scenario(c) for c in configs}
    sets = parse_sets(getattr(args, 'set', None))
    points = sweep_points(sets)
    for config in configs:
        for point in points:
            scenario = _scenario(config, _point_json(point))     # a bad key or value fails here, before any run
            for a in algorithms:
                check_algorithm(scenario, a)                     # so do defaults too large, or a missing file
    paper = None
    if getattr(args, 'paper', None):
        try:
            paper = comparison.read_paper_table(args.paper)
        except ValueError as exc:
            raise UsageError(f'--paper {exc}') from None
    cases = list(args.cases or CASES)
    out = Path(args.out)
    params = {'seed': args.seed, 'steps': args.steps, 'warmup': args.warmup}
    if sets:
        params['set'] = [[k, v] for k, v in sets]
    done = load_done(out, params)
    # A point that sets steps or warmup runs with its own value (None: the overridden scenario's).
    ceiling = getattr(args, 'ceiling', False)
    planned = algorithms + [MOBILE] if ceiling else algorithms
    tasks = [(c, _point_json(p), case, a, r, args.seed, None if 'steps' in p else args.steps,
              None if 'warmup' in p else args.warmup)
             for c in configs for p in points for case in cases for a in planned for r in range(args.runs)
             if (c, _point_json(p), case, a, r) not in done]
    total = len(configs) * len(points) * len(cases) * len(planned) * args.runs
    head = f'mtd experiments: {total} runs ({total - len(tasks)} already in {out})'
    if tasks:
        texts = {c: scenarios[c].text for c in configs}
        with dask_client(scheduler, args.jobs or local_cores()) as client, open_log(out, params) as log:
            workers = len(client.scheduler_info()['workers'])
            where = f' at {scheduler}' if scheduler else ''
            print(f'{head}, {workers} workers{where}', file=sys.stderr)
            with Progress(len(tasks), label='grid') as bar:
                failed = run_grid(client, tasks, texts, log, done, bar)
        if failed:
            print(f'mtd experiments: {len(failed)} of {len(tasks)} runs failed'
                  f'{f" (the first {FAILURES_SHOWN} above)" if len(failed) > FAILURES_SHOWN else " (above)"}; '
                  f'the others are in {out}/runs.jsonl and a rerun retries only the failed; no tables written',
                  file=sys.stderr)
            return 1
    else:
        print(f'{head}, nothing to run', file=sys.stderr)
    try:
        rows = aggregate_rows(done, configs, cases, planned, points)
    except ValueError:          # metrics.aggregate: no run of a cell had a target in the area
        raise UsageError(f'no run of some cell had a target in the area in {args.steps} steps after a warm-up of '
                         f'{args.warmup}: nothing to average (a longer --warmup lets targets enter)') from None
    ceilings = ceiling_rows(configs, points, cases) if ceiling else None
    add_static_to_mobile(rows, ceilings)
    if ceilings:
        mobile = {(r['config'], _point_json(r['set']), r['case']): r for r in rows if r['algorithm'] == MOBILE}
        write_csv([{**row, 'config': c, 'set': p, 'case': case, 'ceiling': kind}
                   for (c, p, case), static in ceilings.items()
                   for kind, row in (('static', static), ('mobile', mobile.get((c, p, case)))) if row is not None],
                  ('config', 'set', 'case', 'ceiling', 'k0', 'k1', 'k2', 'k3', 'k4plus'), out / 'ceiling.csv')
    algorithm_rows = [r for r in rows if r['algorithm'] != MOBILE]
    write_comparisons(algorithm_rows, configs, points, paper, out)
    from . import plots
    if sets:
        keys = [k for k, _ in sets]
        columns = ('config', *keys, *CSV_COLUMNS[1:], *SWEEP_COLUMNS)
        write_csv([{**r, **{k: json.dumps(r[k]) if not isinstance(r[k], str) else r[k] for k in keys}} for r in rows],
                  columns, out / 'table2.csv')
        (out / 'table2.md').write_text(markdown_tables(rows, configs, ceilings))
        plots.sweep(algorithm_rows, configs, points, out / 'sweep.png', point_label)
        print(markdown_tables(rows, configs, ceilings))
        print(f'wrote {out}/table2.csv, table2.md and sweep.png')
        return 0
    write_csv(rows, CSV_COLUMNS, out / 'table2.csv')
    (out / 'table2.md').write_text(markdown_tables(rows, configs, ceilings))
    plots.k_histograms(algorithm_rows, configs, out / 'k_histograms.png')
    for algorithm, case in [(a, 'unknown' if a == 'parker' else 'known') for a in algorithms]:
        if 'standard' in scenarios:
            plots.trails_snapshot(scenarios['standard'], case, algorithm, args.seed,
                                  out / f'trails_{algorithm}.png')
    print(markdown_tables(rows, configs, ceilings))
    print(f'wrote {out}/table2.csv, table2.md, k_histograms.png and trails_*.png')
    return 0
