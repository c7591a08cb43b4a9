"""Tables of results: k-histograms for people, rows as CSV."""

import csv


def histogram_table(agg, title):
    lines = [title, '  k   fraction   95% CI']
    for k, (f, ci) in enumerate(zip(agg.k, agg.ci95)):
        lines.append(f'  {k:<3d} {f:8.4f}   ±{ci:.4f}')
    lines.append(f'  A = {agg.A:.3f} targets observed per step (±{agg.A_ci95:.3f}); '
                 f'A_norm = {agg.A_norm:.4f} (= 1 - f0)')
    return '\n'.join(lines)


def write_csv(rows, columns, path, float_format='.6f'):
    """One row per dict of `rows`, the `columns` in order; numbers that are not int get `float_format`."""
    with open(path, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([r[c] if isinstance(r[c], (str, int)) else format(r[c], float_format) for c in columns])
