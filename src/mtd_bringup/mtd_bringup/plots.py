"""Plots a person can read: k-histograms per config, and sensor trails like the paper's Figs. 2a-2c."""

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mtd_core.engine import run_once  # noqa: E402
from mtd_core.scene import draw_scene  # noqa: E402

COLORS = {'krishna': '#1f77b4', 'parker': '#ff7f0e', 'sj': '#2ca02c', 'random': '#7f7f7f',
          'stationary': '#bcbd22', 'local': '#9467bd', 'policy': '#d62728'}


def k_histograms(rows, configs, path):
    configs = [c for c in configs if any(r['config'] == c for r in rows)]
    fig, axes = plt.subplots(len(configs), 2, figsize=(10, 2.6 * len(configs)), squeeze=False, sharey=True)
    for i, config in enumerate(configs):
        for j, case in enumerate(('known', 'unknown')):
            ax = axes[i][j]
            sub = [r for r in rows if r['config'] == config and r['case'] == case]
            width = 0.8 / max(len(sub), 1)
            for n, r in enumerate(sub):
                values = [r['k0'], r['k1'], r['k2'], r['k3'] + r['k4plus']]
                ax.bar(np.arange(4) + n * width, values, width, label=r['algorithm'],
                       color=COLORS.get(r['algorithm']))
            ax.set_xticks(np.arange(4) + 0.4 - width / 2, ['k=0', 'k=1', 'k=2', 'k≥3'])
            ax.set_title(f'{config} / {case}', fontsize=9)
            ax.set_ylim(0, 1)
            if i == 0 and j == 0:
                ax.legend(fontsize=8)
    fig.supylabel('fraction of targets in the area')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep(rows, configs, points, path, label):
    """k0 and k1 (with 95% intervals) of every algorithm against the sweep's points, per config and case."""
    configs = [c for c in configs if any(r['config'] == c for r in rows)]
    cases = [c for c in ('known', 'unknown') if any(r['case'] == c for r in rows)]
    x = np.arange(len(points))
    fig, axes = plt.subplots(2 * len(configs), len(cases), figsize=(5.5 * len(cases), 2.8 * 2 * len(configs)),
                             squeeze=False, sharex=True)
    for i, config in enumerate(configs):
        for j, case in enumerate(cases):
            for row, k in enumerate(('k0', 'k1')):
                ax = axes[2 * i + row][j]
                for algorithm in dict.fromkeys(r['algorithm'] for r in rows):
                    mine = [r for r in rows if (r['config'], r['case'], r['algorithm']) == (config, case, algorithm)]
                    sub = [next((r for r in mine if r['set'] == p), None) for p in points]
                    ys = [r[k] if r else np.nan for r in sub]
                    errs = [r[f'{k}_ci95'] if r else np.nan for r in sub]
                    ax.errorbar(x, ys, yerr=errs, marker='o', ms=4, capsize=3, label=algorithm,
                                color=COLORS.get(algorithm))
                ax.set_ylabel(f'{k} ({"unseen" if k == "k0" else "seen by exactly one"})', fontsize=8)
                ax.set_ylim(0, 1)
                ax.set_title(f'{config} / {case}', fontsize=9)
                ax.grid(alpha=0.3)
                if i == 0 and j == 0 and row == 0:
                    ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xticks(x, [label(p) for p in points], rotation=30, ha='right', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def trails_snapshot(scenario, case, algorithm, seed, path, steps=400):
    """The last `steps` steps of sensor trails, the obstacles and the targets at the end."""
    result = run_once(scenario, case, algorithm, seed, 0, steps=steps, keep_trails=True)
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_scene(ax, scenario.area, scenario.fov, scenario.obstacles, result.trails, result.last.targets,
               f'{algorithm}, {case} case: sensor trails over {steps} steps')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
