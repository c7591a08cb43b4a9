"""mtd's benchmarks from one entry point: list them, or run one by name.

    .venv/bin/python -m benchmarks                          # the list: name, what it measures, its ratio
    .venv/bin/python -m benchmarks NAME [--quick] [--json] [--out DIR] [ARGS ...]

Each benchmark is a script in this folder with its own command line, which
ARGS go to (`python -m benchmarks engine --runs 1` is `python
benchmarks/engine_speed.py --runs 1`). The shared options:

  --quick     a few steps of everything the benchmark does, to see that it runs (tests/test_benchmarks.py);
              its figures mean nothing
  --json      the figures as JSON on stdout (the script's own output goes to stderr): the benchmark, the
              command, the commit and date, every table, and the ratio the benchmark exists for
  --out DIR   write DIR/NAME.md (command, commit, date, tables) and DIR/NAME.json; a benchmark that
              writes files of its own (cost, soak, digest) writes them in DIR too

Every benchmark prints its figures as Markdown tables (benchmarks/tables.py), one column of which is
the ratio it exists for: a figure of this tree against a reference measured in the same run.
"""

import argparse
import csv
import datetime
import json
import math
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from tables import markdown, parse  # noqa: E402


@dataclass
class Benchmark:
    name: str
    script: str
    what: str
    ratio: str                      # the ratio's column
    quick: list                     # argument lists, run in turn; '{out}' is the output folder
    out: list = field(default_factory=list)     # the script's own arguments for --out DIR ('{out}')
    adapter: object = None          # stdout, out folder -> tables, for a script that prints no Markdown


def distributed_tables(stdout, _out):
    """distributed_speed.py's columns (launch beside the ping-pong, or beside its floor in pairs) as tables."""
    launches, pairs = [], []
    for line in stdout.splitlines():
        tokens = line.split()
        if len(tokens) == 11 and tokens[2].isdigit() and tokens[3] in ('yes', 'no'):
            launches.append(tokens)
        elif len(tokens) in (5, 8) and tokens[1].isdigit() and not tokens[0].startswith('#'):
            pairs.append(tokens)
    tables = []
    if launches:
        tables.append({'columns': ['algorithm', 'case', 'K', 'bag', 'steps/s', 'ping-pong ticks/s', 'ratio',
                                   'agent MiB', 'world MiB', 'evaluator MiB', 'bag KB / 1000 steps'],
                       'rows': launches})
    if pairs:
        columns = ['algorithm', 'pair', 'floor steps/s', 'launch steps/s', 'ratio']
        if len(pairs[0]) == 8:
            columns += ['before steps/s', 'before ratio', 'after / before']
        tables.append({'columns': columns, 'rows': pairs})
    return tables


def digest_tables(stdout, _out):
    """digest.py's lines: the digest of all runs, and the check against a saved one."""
    runs = re.findall(r'^all (\d+) runs: ([0-9a-f]{64})', stdout, re.M)
    passed = re.search(r'^digest check passed: (\d+) runs identical', stdout, re.M)
    failed = re.search(r'^digest check FAILED: (\d+) of (\d+) runs differ, (\d+) not saved', stdout, re.M)
    if not runs or not (passed or failed):
        return []
    total = int(runs[-1][0])
    same = int(passed.group(1)) if passed else total - int(failed.group(1)) - int(failed.group(3))
    return [{'columns': ['runs', 'sha256 of all runs', 'identical to the saved digests', 'identical / runs'],
             'rows': [[str(total), runs[-1][1], str(same), f'{same / total:.3f}']]}]


def grid_agree_tables(stdout, _out):
    """grid_agree.py's last line: cells identical, within both intervals, apart, in one grid only."""
    m = re.search(r'^(\d+) cells: (\d+) identical, (\d+) within both intervals, (\d+) apart, (\d+) in one grid only',
                  stdout, re.M)
    if not m:
        return []
    cells, same, within, apart, alone = (int(g) for g in m.groups())
    return [{'columns': ['cells', 'identical', 'within both intervals', 'apart', 'in one grid only', 'agree / cells'],
             'rows': [[str(cells), str(same), str(within), str(apart), str(alone),
                       f'{(same + within) / max(cells + alone, 1):.3f}']]}]


def soak_tables(_stdout, out):
    """soak.py's runs.csv: how each launch ended, and how many held."""
    path = Path(out) / 'runs.csv'
    if not path.exists():
        return []
    rows = list(csv.DictReader(path.open()))
    keys = ['run', 'kind', 'algorithm', 'case', 'seed', 'outcome', 'equals_sim', 'leftover_procs', 'leftover_ports',
            'leftover_shm', 'held']
    held = sum(r['held'] == 'yes' for r in rows)
    return [{'columns': keys, 'rows': [[r[k] for k in keys] for r in rows]},
            {'columns': ['runs', 'held', 'held / runs'], 'rows': [[str(len(rows)), str(held),
                                                                    f'{held / max(len(rows), 1):.3f}']]}]


BENCHMARKS = [
    Benchmark('engine', 'engine_speed.py', "in-process CPU s per run of every algorithm; Krishna's decide() against T",
              'x stationary', [['--runs', '1', '--steps', '100', '--warmup', '20', '--parts', 'engine', 'krishna',
                                '--horizons', '4', '6']]),
    Benchmark('grid', 'engine_speed.py', "the paper's grid projected on this machine's cores", 'projected / target',
              [['--parts', 'grid', '--configs', 'standard', '--steps', '100', '--warmup', '20']]),
    Benchmark('paired-engine', 'paired_engine_speed.py', 'in-process CPU s per run, this tree against another checkout',
              'after / before', [['--before', str(ROOT), '--pairs', '1', '--cases', 'stationary:standard:known']]),
    Benchmark('startup', 'startup_speed.py', "a short launch's start-up, this tree against another checkout",
              'CPU after / before', [['--before', str(ROOT), '--pairs', '1', '--algorithms', 'random', '--steps', '2']]),
    Benchmark('distributed', 'distributed_speed.py', 'the lockstep against its same-traffic floor (or the ping-pong)',
              'ratio', [['--floor', '1', '--steps', '80', '--short', '30', '--warmup', '20', '--algorithms', 'parker']],
              adapter=distributed_tables),
    Benchmark('cost', 'cost_growth.py', 'steps/s, memory and bytes a step against sensors and targets',
              'distributed / in-process', [['--sensors', '5', '--lambda-x', '1', '--steps', '20', '--inprocess-steps',
                                            '50', '--k1-max', '0', '--out', '{out}']], out=['--out', '{out}']),
    Benchmark('memory', 'agent_memory.py', "every process's resident memory over a whole launch, K = 1 and K = 5",
              '/ 250 MB', [['--steps', '20', '--warmup', '20', '--k', '5']]),
    Benchmark('bag', 'bag_speed.py', '`mtd report` and `mtd replay --fast` against `mtd sim` on one bag',
              '/ mtd sim', [['--steps', '100']]),
    Benchmark('foxglove', 'foxglove_speed.py', 'what the live view costs the lockstep', '/ without',
              [['--rounds', '1', '--steps', '40', '--warmup', '20', '--agents-per-process', '5']]),
    Benchmark('attack', 'attack.py', 'a stranger in a live run: equal results, what it cost', 'attacked / clean',
              [['--steps', '60', '--warmup', '20', '--runs', 'sj:unknown', '--agents-per-process', '5']]),
    Benchmark('multihost', 'multihost_speed.py', 'one run over three network-namespace hosts, under loss (root)',
              'x one host', [['--steps', '40', '--losses', '0', '--agents-per-process', '5']]),
    Benchmark('soak', 'soak.py', 'launches back to back, a long one beside, hogs and faults: how each ended',
              'held / runs', [['--launches', '1', '--steps', '40', '--warmup', '20', '--seeds', '1', '--algorithms',
                               'random', '--long-steps', '0', '--out', '{out}']], out=['--out', '{out}'],
              adapter=soak_tables),
    Benchmark('env', 'env_speed.py', 'the learning env against `engine.run_once`, in pairs', 'env / run_once',
              [['--pairs', '1', '--steps', '100']]),
    Benchmark('digest', 'digest.py', 'digests of full-length runs: a speed change changes no number',
              'identical / runs', [['--runs', '1', '--configs', 'standard', '--cases', 'known', '--algorithms',
                                    'stationary', '--jobs', '1', '--out', '{out}/digest.json'],
                                   ['--runs', '1', '--configs', 'standard', '--cases', 'known', '--algorithms',
                                    'stationary', '--jobs', '1', '--check', '{out}/digest.json']],
              out=['--out', '{out}/digest.json'], adapter=digest_tables),
    Benchmark('grid-agree', 'grid_agree.py', "two grids' table2.csv cell by cell, within each other's 95 % interval",
              'agree / cells', [['docs/table2.csv', 'docs/table2.csv']], adapter=grid_agree_tables),
    Benchmark('mobile-ceiling', 'mobile_ceiling_speed.py', "the mobile ceiling's run against the three algorithms'",
              'ratio', [['--pairs', '1', '--steps', '50', '--configs', 'standard']]),
]
BY_NAME = {b.name: b for b in BENCHMARKS}


def commit():
    """This tree's commit as a run starts, with '+changes' when src/ or benchmarks/ differ from it."""
    def git(*args):
        return subprocess.run(['git', *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    head = git('rev-parse', '--short', 'HEAD') or 'unknown'
    return head + ('+changes' if git('status', '--porcelain', '--', 'src', 'benchmarks') else '')


def ratio_values(benchmark, tables):
    """The values of the ratio column, from every table that has it."""
    values = []
    for table in tables:
        for i, column in enumerate(table['columns']):
            if benchmark.ratio in column:
                values += [row[i] for row in table['rows']]
    return values


def run(benchmark, argv_lists, out, as_json):
    """Run the script once per argument list; its tables, the ratio and the exit code."""
    stdout, code, commands = '', 0, []
    for argv in argv_lists:
        command = [sys.executable, str(HERE / benchmark.script), *[a.replace('{out}', str(out)) for a in argv]]
        commands.append(command)
        proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        for line in proc.stdout:
            stdout += line
            print(line, end='', file=sys.stderr if as_json else sys.stdout, flush=True)
        code = proc.wait() or code
    tables = benchmark.adapter(stdout, out) if benchmark.adapter else parse(stdout)
    return tables, ratio_values(benchmark, tables), commands, code


def main(argv=None):
    parser = argparse.ArgumentParser(prog='python -m benchmarks', description=__doc__.splitlines()[0],
                                     allow_abbrev=False)
    parser.add_argument('name', nargs='?', help='the benchmark; none: list them')
    parser.add_argument('--quick', action='store_true', help='a few steps of everything, to see that it runs')
    parser.add_argument('--json', action='store_true', help='the figures as JSON on stdout')
    parser.add_argument('--out', type=Path, help='write NAME.md and NAME.json (and the files it writes) in this folder')
    args, rest = parser.parse_known_args(argv)
    if args.name is None:
        print(markdown(('name', 'script', 'what it measures', 'its ratio'),
                       [(b.name, f'benchmarks/{b.script}', b.what, b.ratio) for b in BENCHMARKS]))
        return 0
    if args.name not in BY_NAME:
        print(f'python -m benchmarks: no benchmark {args.name!r} (one of {", ".join(BY_NAME)})', file=sys.stderr)
        return 2
    if args.quick and rest:
        print(f'python -m benchmarks: --quick takes no arguments of the script ({" ".join(rest)})', file=sys.stderr)
        return 2
    benchmark = BY_NAME[args.name]
    measured_at = commit(), datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d')
    with tempfile.TemporaryDirectory(prefix=f'mtd-bench-{benchmark.name}-') as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        own = benchmark.out if args.out and not any(a in rest for a in ('--out', '--check')) else []
        argv_lists = benchmark.quick if args.quick else [[*rest, *own]]
        tables, ratio, commands, code = run(benchmark, argv_lists, out, args.json)
    shown = [' '.join(['.venv/bin/python', str(Path(c[1]).relative_to(ROOT)), *c[2:]]) for c in commands]
    result = {'benchmark': benchmark.name, 'commands': shown, 'commit': measured_at[0], 'date': measured_at[1],
              'quick': args.quick,
              'exit': code, 'tables': tables, 'ratio': {'column': benchmark.ratio, 'values': ratio}}
    text = '\n\n'.join([f'{benchmark.name}: `{"`, then `".join(shown)}` at {result["commit"]} on {result["date"]}',
                        *(markdown(t['columns'], t['rows']) for t in tables)])
    if args.out:
        (args.out / f'{benchmark.name}.json').write_text(json.dumps(result, indent=1) + '\n')
        (args.out / f'{benchmark.name}.md').write_text(text + '\n')
    if args.json:
        print(json.dumps(result, indent=1))
    elif benchmark.adapter:
        print('\n' + text)
    if not ratio or not all(_positive(v) for v in ratio):
        print(f'python -m benchmarks: {benchmark.name} printed no ratio ({benchmark.ratio!r})', file=sys.stderr)
        return code or 1
    return code


def _positive(text):
    """Whether a ratio cell ('0.93', or '0.93 (0.90 .. 0.95)') starts with a finite number, 0 or more."""
    try:
        value = float(text.split()[0])
    except (ValueError, IndexError):
        return False
    return math.isfinite(value) and value >= 0


if __name__ == '__main__':
    sys.exit(main())
