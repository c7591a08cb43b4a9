"""Tables of results: k-histograms for people, rows as CSV."""

import csv
import math

#: What stands in for a 95% interval that one run cannot give.
NO_INTERVAL = 'the 95% interval needs two runs'


def plus_minus(ci, digits=3):
    """' ± 0.012' after a value, or nothing when one run gave no interval (the table's note says so)."""
    return f' ± {ci:.{digits}f}' if math.isfinite(ci) else ''


def runs_text(n):
    return f'{n} run' if n == 1 else f'{n} runs'


def histogram_table(agg, title):
    if agg.runs < 2:
        lines = [title, f'  k   fraction   ({NO_INTERVAL}: --runs 2 or more)']
        lines += [f'  {k:<3d} {f:8.4f}' for k, f in enumerate(agg.k)]
        lines.append(f'  A = {agg.A:.3f} targets observed per step; A_norm = {agg.A_norm:.4f} (= 1 - f0)')
        return '\n'.join(lines)
    lines = [title, '  k   fraction   95% CI']
    for k, (f, ci) in enumerate(zip(agg.k, agg.ci95)):
        lines.append(f'  {k:<3d} {f:8.4f}   ±{ci:.4f}')
    lines.append(f'  A = {agg.A:.3f} targets observed per step (±{agg.A_ci95:.3f}); '
                 f'A_norm = {agg.A_norm:.4f} (= 1 - f0)')
    return '\n'.join(lines)


def k_columns(fractions):
    """k0 .. k3 and k4plus of a k-histogram (fractions for k = 0 .. S), as the tables' columns."""
    k = [float(f) for f in fractions] + [0.0] * max(0, 4 - len(fractions))
    return {'k0': k[0], 'k1': k[1], 'k2': k[2], 'k3': k[3], 'k4plus': float(sum(k[4:]))}


def write_csv(rows, columns, path, float_format='.6f'):
    """One row per dict of `rows`, the `columns` in order; numbers that are not int get `float_format`."""
    with open(path, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([r[c] if isinstance(r[c], (str, int)) else format(r[c], float_format) for c in columns])


def missing_lines(summary):
    """One line per live agent's topic the evaluator did not hear every message of: a run whose record is short."""
    return [f'the evaluator heard {m["heard"]} of the {m["expected"]} messages {m["sender"]} sent on {m["topic"]}: '
            f'the bandwidth figures and the bag lack the rest' for m in summary.get('missing', [])]


def short_lines(summary):
    """One line per step an agent decided without a live peer's message: the run is not the deterministic one."""
    return [f'sensor {s["sensor"]} decided step {s["step"]} without the messages of peers {s["missing"]} '
            '(later than peer_timeout): the run is not the one mtd sim gives' for s in summary.get('short', [])]


def trouble_lines(summary):
    """One line per kind of trouble in a run's summary: dropped messages and strangers on its topics."""
    lines = []
    by_kind = {}
    for row in summary.get('dropped', []):
        key = (row['node'], row['kind'])
        total, where = by_kind.get(key, (0, set()))
        by_kind[key] = (total + row['count'], where | {f'{row["topic"]} (as {row["writer"]})'})
    for (node, kind), (total, where) in sorted(by_kind.items()):
        shown = ', '.join(sorted(where)[:4]) + (f' and {len(where) - 4} more' if len(where) > 4 else '')
        lines.append(f'the {node} dropped {total} messages ({kind}): {shown}')
    for row in summary.get('intruders', []):
        lines.append(f'{row["topic"]} had {len(row["writers"])} writers, the run has {row["expected"]}: '
                     f'{", ".join(row["writers"])}')
    return lines
