"""`mtd report`: a run's figures recomputed offline from its bag, and checked against it.

A bag is the record of a run. The report recounts every step's k-histogram
from the recorded ground truth and observations, with the evaluator's
decoders on the same CDR bytes and its counter (metrics.StepCounter), and
checks the result against the histograms the evaluator recorded, so a bag
proves its own figures. It needs no ROS graph: messages
are deserialized with rclpy.serialization, no rclpy context is created.

A bag whose recorder was killed ends without a footer; the report then
stands on the complete chunks and says it is partial.
"""

import csv
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import UInt32MultiArray
from visualization_msgs.msg import Marker

from mtd_core import metrics
from mtd_core.checks import MAX_RUNS, MAX_SEED, MAX_STEPS, MAX_WARMUP
from mtd_core.scenario import parse_scenario
from mtd_interfaces import convert, topics
from mtd_interfaces.bag import BagError, read_bag, read_metadata

from . import report_html
from .errors import UsageError
from .report_format import histogram_table, missing_lines, runs_text, short_lines, trouble_lines
from .sim import short_path

#: Keys the 'mtd' metadata record of a run bag must hold.
RUN_KEYS = ('scenario', 'scenario_yaml', 'case', 'algorithm', 'seed', 'steps', 'warmup')


@dataclasses.dataclass(frozen=True)
class RunBag:
    """What a run bag says about itself: the scenario and the run's parameters."""

    path: Path
    scenario: object
    case: str
    algorithm: str
    seed: int
    run: int
    steps: int
    warmup: int


def open_run_bag(path):
    """The run described by a bag's 'mtd' metadata; BagError for anything that is not a run bag."""
    path = Path(path)
    metadata = read_metadata(path)
    info = metadata.get('mtd')
    if info is None:
        why = 'the file ends before it' if read_bag(path).truncated else 'not a bag recorded by an mtd run'
        raise BagError(f"{path}: no 'mtd' metadata record ({why})")
    missing = [k for k in RUN_KEYS if k not in info]
    if missing:
        raise BagError(f"{path}: 'mtd' metadata lacks {', '.join(missing)}")
    try:
        numbers = {k: int(info.get(k, '0')) if len(info.get(k, '0')) <= 30 else None
                   for k in ('seed', 'run', 'steps', 'warmup')}
    except ValueError:
        numbers = {'seed': None}
    for key, high in (('seed', MAX_SEED), ('run', MAX_RUNS), ('steps', MAX_STEPS), ('warmup', MAX_WARMUP)):
        if numbers.get(key) is None or not 0 <= numbers[key] <= high:
            raise BagError(f"{path}: 'mtd' metadata's {key} is not a whole number in 0 .. {high}")
    scenario = parse_scenario(info['scenario_yaml'], f'{path} (embedded scenario)', legacy_fov=True)
    scenario = dataclasses.replace(scenario, name=info['scenario'])
    return RunBag(path=path, scenario=scenario, case=info['case'], algorithm=info['algorithm'], **numbers)


@dataclasses.dataclass
class BagReport:
    run: RunBag
    truncated: bool
    counts: dict             # step -> recomputed counts k = 0..S, every step the bag completes
    recorded: dict           # step -> counts the evaluator recorded on /mtd/histogram
    positions: dict          # step -> (S, 2) sensor positions from the observations' SELF rows
    truth: dict              # step -> (N, 5) ground truth (id, x, y, vx, vy)
    k: dict                  # step -> (N,) how many sensors saw each target of truth[step]
    obstacles: np.ndarray
    dropped: int             # messages the evaluator would also have dropped as malformed

    @property
    def last_step(self):
        return max(self.counts, default=None)

    @property
    def measured_steps(self):
        return [s for s in sorted(self.counts) if s >= self.run.warmup]

    @property
    def measured_counts(self):
        """(steps, S + 1), the same array as the launch summary's 'counts'."""
        rows = [self.counts[s] for s in self.measured_steps]
        return np.array(rows, dtype=np.int64).reshape(-1, self.run.scenario.n_sensors + 1)

    @property
    def mismatches(self):
        """(step, recorded or None, recomputed or None) for every step where the two differ."""
        out = []
        for step in sorted(set(self.counts) | set(self.recorded)):
            mine, theirs = self.counts.get(step), self.recorded.get(step)
            if mine is None or theirs is None or not np.array_equal(mine, theirs):
                out.append((step, theirs, mine))
        return out

    @property
    def partial(self):
        return self.truncated or len(self.measured_steps) < self.run.steps

    def partial_note(self):
        if self.truncated:
            return f'PARTIAL: bag truncated after step {self.last_step}'
        return f'PARTIAL: run ended after step {self.last_step} of {self.run.warmup + self.run.steps - 1}'


def analyse(path):
    """Recount every step of a run bag; BagError if it is not a readable run bag."""
    run = open_run_bag(path)
    n = run.scenario.n_sensors
    observation_topics = {topics.observation_topic(i) for i in range(n)}
    wanted = {topics.TARGETS, topics.HISTOGRAM, topics.OBSTACLES} | observation_topics
    reader = read_bag(run.path, topics=wanted, raw=True)
    counter = metrics.StepCounter(n)
    recounted, positions, truth, seen_by = {}, {}, {}, {}
    recorded = {}
    obstacles = run.scenario.obstacles
    dropped = 0
    for m in reader:
        try:
            counted = None
            if m.topic == topics.TARGETS:
                counted = counter.add_truth(*convert.decode_targets(m.msg))
            elif m.topic in observation_topics:
                step, sensor, position, targets, _ = convert.decode_observation(m.msg)
                counted = counter.add_observation(step, sensor, targets[:, 0], position)
            elif m.topic == topics.HISTOGRAM:
                step, histogram = convert.decode_histogram(deserialize_message(m.msg, UInt32MultiArray))
                recorded.setdefault(step, histogram)
            else:
                obstacles = convert.decode_obstacles(deserialize_message(m.msg, Marker))
        except (convert.MessageError, ValueError, TypeError, RuntimeError):
            dropped += 1
            continue
        if counted is not None and counted.step not in recounted:
            # A repeated step keeps its first count, as recorded.setdefault does.
            recounted[counted.step] = counted.counts
            positions[counted.step] = np.array([counted.seen[i][1] for i in sorted(counted.seen)])
            truth[counted.step] = counted.targets
            seen_by[counted.step] = counted.k
    if reader.truncated:
        # A step counted from data whose histogram fell into the lost chunk cannot be checked.
        last_recorded = max(recorded, default=-1)
        recounted = {s: c for s, c in recounted.items() if s <= last_recorded}
    return BagReport(run=run, truncated=reader.truncated, counts=recounted, recorded=recorded,
                     positions=positions, truth=truth, k=seen_by,
                     obstacles=obstacles, dropped=dropped)


def aggregate(report):
    """The figures `mtd launch` prints for this run, from the measured steps."""
    return metrics.aggregate([metrics.summarize_run(report.measured_counts)])


def write_csv(report, path):
    n = report.run.scenario.n_sensors
    with open(path, 'w', newline='', encoding='utf-8') as f:
        writer = csv.writer(f)
        writer.writerow(['step', 'n_targets', *(f'k{k}' for k in range(n + 1))])
        for step in sorted(report.counts):
            counts = report.counts[step]
            writer.writerow([step, int(counts.sum()), *(int(c) for c in counts)])


def write_plots(report, agg, out_dir, title):
    from . import plots  # matplotlib takes a second to import: not for a bag that is refused
    plt = plots.plt
    scenario = report.run.scenario

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ks = np.arange(len(agg.k))
    errors = None if not np.isfinite(agg.ci95).all() else agg.ci95
    ax.bar(ks, agg.k, yerr=errors, color=plots.COLORS.get(report.run.algorithm, 'tab:blue'))
    ax.set_xticks(ks, [f'k={k}' for k in ks])
    ax.set_ylim(0, 1)
    ax.set_ylabel('fraction of targets in the area')
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / 'k_histogram.png', dpi=110)
    plt.close(fig)

    steps = report.measured_steps
    trails = np.stack([report.positions[s] for s in steps])
    fig, ax = plt.subplots(figsize=(5, 5))
    plots.draw_scene(ax, scenario.area, scenario.fov, report.obstacles, trails, report.truth[steps[-1]],
                     f'{report.run.algorithm}, {report.run.case} case: sensor trails, steps {steps[0]}-{steps[-1]}')
    fig.tight_layout()
    fig.savefig(out_dir / 'trails.png', dpi=110)
    plt.close(fig)


def live_trouble(path):
    """The trouble lines of the run that recorded the bag (its 'mtd_trouble' metadata), if it has any."""
    record = read_metadata(path).get('mtd_trouble', {})
    try:
        summary = {key: json.loads(record.get(key, '[]')) for key in ('dropped', 'intruders', 'missing', 'short')}
        return trouble_lines(summary) + missing_lines(summary) + short_lines(summary)
    except (ValueError, TypeError, KeyError, AttributeError):
        return ["the bag's mtd_trouble metadata is not what a recorder writes"]


def _show(counts):
    return 'none' if counts is None else '[' + ' '.join(str(int(c)) for c in counts) + ']'


def main(args):
    path = Path(args.bag)
    try:
        report = analyse(path)
    except BagError as exc:
        raise UsageError(str(exc)) from None
    run = report.run
    if not report.measured_steps:
        where = 'before any complete step' if report.last_step is None else f'after step {report.last_step}'
        raise UsageError(f'{path}: bag ends {where}, before the first measured step {run.warmup}: nothing to report')
    if not report.measured_counts.any():
        ending = f'bag truncated after step {report.last_step}, ' if report.truncated else ''
        raise UsageError(f'{path}: {ending}no measured step had a target in the area: nothing to report')
    agg = aggregate(report)
    mismatches = report.mismatches
    for step, recorded, recomputed in mismatches[:10]:
        print(f'mtd report: MISMATCH at step {step}: recorded {_show(recorded)}, recomputed {_show(recomputed)}',
              file=sys.stderr)
    if len(mismatches) > 10:
        print(f'mtd report: ... and {len(mismatches) - 10} more mismatched steps', file=sys.stderr)

    out_dir = Path(args.out) if args.out else path.with_name(f'{path.stem}-report')
    title = (f'{run.scenario.name} / {run.case} / {run.algorithm} (bag {path.name}): '
             f'{runs_text(agg.runs)} x {agg.steps} steps, seed {run.seed}')
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_csv(report, out_dir / 'histogram.csv')
        write_plots(report, agg, out_dir, title)
    except OSError as exc:
        raise UsageError(f'{out_dir}: cannot write the report: {exc.strerror or exc}') from None
    notes = report_notes(report, mismatches, path)
    page = None
    if getattr(args, 'html', None) is not None:
        page = Path(args.html) if args.html else out_dir / 'report.html'
        try:
            report_html.write(report, agg, title, notes, out_dir, page)
        except (OSError, ValueError) as exc:   # ValueError: a NUL in the path
            raise UsageError(f'--html {short_path(page)}: cannot write the page: '
                             f'{getattr(exc, "strerror", None) or exc}') from None

    if args.json:
        if report.partial:
            print(f'mtd report: {report.partial_note()}', file=sys.stderr)
        out = agg.as_dict()
        out.update(scenario=run.scenario.name, case=run.case, algorithm=run.algorithm, seed=run.seed,
                   partial=report.partial, steps_recorded=len(report.recorded), matches_recorded=not mismatches)
        print(json.dumps(out))
    else:
        if report.partial:
            print(report.partial_note())
        print(histogram_table(agg, title))
        for line in notes[1 if report.partial else 0:]:
            print(f'  {line}')
        print(f'  written: {out_dir}/ (histogram.csv, k_histogram.png, trails.png)')
        if page is not None:
            print(f'  written: {page} (open it in a browser; it needs no network)')
    return 1 if mismatches else 0


def report_notes(report, mismatches, path):
    """The lines under the table: partial, the check against the recorded histograms, drops, live trouble."""
    notes = [report.partial_note()] if report.partial else []
    if mismatches:
        notes.append(f'recorded /mtd/histogram: {len(mismatches)} of {len(report.recorded)} steps DO NOT MATCH '
                     f'the histograms recomputed from the detections')
    else:
        notes.append(f'recorded /mtd/histogram: all {len(report.recorded)} steps match the recomputed histograms')
    if report.dropped:
        notes.append(f'{report.dropped} malformed messages were dropped, as the evaluator drops them')
    notes.extend(f'during the run: {line}' for line in live_trouble(path))
    return notes
