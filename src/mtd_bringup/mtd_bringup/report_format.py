"""Human-readable tables of k-histograms."""


def histogram_table(agg, title):
    lines = [title, '  k   fraction   95% CI']
    for k, (f, ci) in enumerate(zip(agg.k, agg.ci95)):
        lines.append(f'  {k:<3d} {f:8.4f}   ±{ci:.4f}')
    lines.append(f'  A = {agg.A:.3f} targets observed per step (±{agg.A_ci95:.3f}); '
                 f'A_norm = {agg.A_norm:.4f} (= 1 - f0)')
    return '\n'.join(lines)
