"""Write docs/sensitivity.md from the sweeps of docs/sensitivity/run.sh.

Usage: [PAPER=CSV] .venv/bin/python docs/sensitivity/report.py [OUT]   (default out/sensitivity)
"""

import csv
import os
import shutil
import sys
from pathlib import Path

from mtd_bringup.comparison import claim_verdicts, paper_comparison, read_paper_table

HERE = Path(__file__).resolve().parent
SWEEPS = [
    ('fov', 'fov', 'FOV reading: the paper\'s "FOV ... 60 pixels" as the side of a square, its half-width '
                   '(a sensing range), or the radius of a circle.'),
    ('sensor_speed', 'sensor_speed', 'Sensor speed per step (targets move 2 per step).'),
    ('target_speed', 'target_speed', 'Target speed per step (sensors move at most 3).'),
    ('warmup', 'warmup', 'Warm-up steps before measuring (the area starts empty).'),
    ('source_speed', 'source_speed', 'Unknown case: how far a source random-walks along its wall per step.'),
    ('emission_frame', 'emission_frame', "What emission headings on [0, pi] are measured from: each source's "
                                         "wall, or the x-axis of the paper's screen (y down)."),
    ('unknown_obstacle', 'unknown_target_obstacle', 'Unknown case: what a target does when its step meets an '
                                                    'obstacle (stay: wait and redraw; follow: walk along it).'),
]
ALGORITHMS = ('krishna', 'parker', 'sj')
#: The page's sections from this heading on are written by hand (issue #21's studies) and kept as they are.
KEPT_FROM = '## The mobile ceiling against the algorithms'
READING = '''## Reading

- The FOV reading is the one choice that moves every number: read as a side of 60 the sensors see
  a quarter of what they see with a range of 60, and the MAE against Table 2(a) doubles. The
  static ceiling (`mtd ceiling`) says why: with the side-60 square even the best parked sensors
  see less than five of the paper's six seen fractions. The default, a range of 60, stands on
  that measurement and on the paper's rectangle ABCD (a circle of radius 60 fits worse too).
- Speeds, warm-up and the source walk move the numbers by a few hundredths, mostly within the
  intervals of 10 runs; a faster sensor helps the followers (Krishna most) and lowers the MAE a
  little, which is no reason to pick it (the defaults stand on the reasons in model.md, not on
  the fit).
- Krishna's lead in the known case survives every setting. Sukhatme-Jung's lead in the unknown
  case does not appear under any: its k1 is level with Parker's at best, and below it where the
  targets are slow, the sensors fast, the emission frame literal or the old obstacle rule is
  used. Parker beating Krishna in the unknown case holds where the intervals can tell, except in
  the screen emission frame: there every unknown-case target drifts down the area in one narrow
  plume below the top source, which Krishna's planning on the emission statistics finds.
  10 runs per point leave most comparisons of the unknown case inside the intervals: the grid
  (50 runs, [results.md](results.md)) narrows them by a factor of about 2.2.
- What keeps SJ below the paper (0.59 single detections in the unknown case) is SJ itself, not a
  world setting: no choice swept here brings it above 0.29, while the paper's 0.81 seen is above
  what the best static placement sees (0.52). See model.md for what of SJ is from its sources.'''
SHOWN = {'holds': 'holds', 'fails': '**fails**', 'overlap': 'cannot tell'}


def rows_of(path):
    with open(path, newline='') as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ('k0', 'k1', 'k2', 'k3', 'k4plus', 'k1_ci95', 'k0_ci95'):
            r[k] = float(r[k])
        r['ci95'] = [r['k0_ci95'], r['k1_ci95'], float('nan'), float('nan')]
    return rows


def main(out):
    paper = read_paper_table(Path(os.environ.get('PAPER', '../shared/data/paper-table2a.csv')))   # as run.sh
    lines = ['# Sensitivity: how the results move with the model choices the paper leaves open', '',
             'Each choice is swept alone on the standard config, the others at their defaults '
             '([model.md](model.md)), 10 runs x 1000 measured steps per cell, seed 1 (every point runs '
             'on the same targets: common random numbers). Made with', '', '```bash',
             'docs/sensitivity/run.sh            # the seven `mtd experiments --set` sweeps, into out/sensitivity',
             '.venv/bin/python docs/sensitivity/report.py   # this page and its plots', '```', '',
             'A cell gives k0 (unseen) / k1 (seen by exactly one sensor) ± the 95% interval of k1. '
             '"MAE" is the mean absolute error against the paper\'s Table 2(a) over the numbers the sweep '
             "has (24, or 12 for the unknown case alone). The three claims are the paper's: Krishna has "
             'the most single detections in the known case (K), SJ in the unknown case (U), and Parker '
             'beats Krishna in the unknown case (P>K); "holds" means the 95% intervals of k1 are apart '
             'in the paper\'s order, "cannot tell" that they overlap, "fails" that they are apart in the '
             'other order.', '']
    verdicts = {}
    for name, key, words in SWEEPS:
        table = Path(out) / name / 'table2.csv'
        if not table.exists():
            lines += [f'## {key}', '', f'(not run: {table} is missing)', '']
            continue
        rows = rows_of(table)
        values = list(dict.fromkeys(r[key] for r in rows))
        cases = list(dict.fromkeys(r['case'] for r in rows))
        cells = [(a, c) for c in cases for a in ALGORITHMS]
        lines += [f'## {key}', '', words, '',
                  '| value | ' + ' | '.join(f'{a} ({c[0].upper()})' for a, c in cells) + ' | MAE | K | U | P>K |',
                  '|---|' + '---|' * (len(cells) + 4)]
        for value in values:
            sub = [r for r in rows if r[key] == value]
            by = {(r['algorithm'], r['case']): r for r in sub}
            shown = [f"{by[c]['k0']:.2f} / {by[c]['k1']:.3f} ± {by[c]['k1_ci95']:.3f}" if c in by else '-'
                     for c in cells]
            _, mae, n = paper_comparison(sub, paper)
            claims = {w: v for w, v, _ in claim_verdicts(sub)}
            names = ('known: Krishna best', 'unknown: SJ best', 'unknown: Parker > Krishna')
            for w in names:
                if w in claims:
                    verdicts.setdefault(w, []).append((key, value, claims[w]))
            lines.append(f'| `{value}` | ' + ' | '.join(shown) + f' | {mae:.3f} |'
                         + ''.join(f' {SHOWN.get(claims.get(w), "-")} |' for w in names))
        png = HERE / f'{name}.png'
        shutil.copyfile(Path(out) / name / 'sweep.png', png)
        lines += ['', f'![{key}](sensitivity/{png.name})', '']
    lines += ["## Do the paper's conclusions survive?", '']
    for claim in ('known: Krishna best', 'unknown: SJ best', 'unknown: Parker > Krishna'):
        got = verdicts.get(claim, [])
        fails = [f'`{k}={v}`' for k, v, r in got if r == 'fails']
        unclear = [f'`{k}={v}`' for k, v, r in got if r == 'overlap']
        held = sum(r == 'holds' for _, _, r in got)
        text = f'- **{claim}**: holds at {held} of {len(got)} points'
        if fails:
            text += f'; **fragile**, it turns the other way at {", ".join(fails)}'
        if unclear:
            text += f'; the intervals overlap at {", ".join(unclear)}'
        lines.append(text + '.')
    lines += ['', READING]
    page = HERE.parent / 'sensitivity.md'
    kept = page.read_text() if page.exists() else ''
    kept = kept[kept.index(KEPT_FROM):] if KEPT_FROM in kept else ''
    page.write_text('\n'.join(lines) + '\n' + (('\n' + kept) if kept else ''))
    print(f'wrote {HERE.parent / "sensitivity.md"}')


if __name__ == '__main__':
    main(sys.argv[1] if len(sys.argv) > 1 else 'out/sensitivity')
