"""Detection histograms: per step, per run, over runs.

Per step, f_k = (targets in the area seen by exactly k sensors) / (targets
in the area), for k = 0 .. S. A step with no target in the area has no
fractions and is left out of the run's average (it is neither a success nor
a failure); the run records how many steps that was. Runs are averaged with
equal weight, and the 95% confidence interval is Student's t over runs.

Parker's A (CMOMMT) is the mean over all steps of the number of targets
observed by at least one sensor; `A_norm` divides by the targets present,
which is 1 - f_0.
"""

import dataclasses
import math

import numpy as np

# Two-sided 95% quantiles of Student's t for 1..30 degrees of freedom.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
         2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
         2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t975(df):
    """Student's t 0.975 quantile; Cornish-Fisher expansion past the table."""
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959963984540054
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)


def target_k(target_ids, seen_ids):
    """k of each of `target_ids`: how many of the sensors' `seen_ids` lists hold it (the page colours by it)."""
    target_ids = np.asarray(target_ids, dtype=np.int64)
    per_target = np.zeros(len(target_ids), dtype=np.int64)
    for ids in seen_ids:
        per_target += np.isin(target_ids, ids)
    return per_target


def detection_counts(target_ids, seen_ids, n_sensors):
    """counts[k] = how many of `target_ids` exactly k of the sensors' `seen_ids` lists hold, k = 0 .. n.

    What the evaluator and `mtd report` compute from the world's ground truth
    and the sensors' observations (the in-process engine counts the same from
    its visibility matrix).
    """
    return np.bincount(target_k(target_ids, seen_ids), minlength=n_sensors + 1)


@dataclasses.dataclass(frozen=True)
class CountedStep:
    step: int
    counts: np.ndarray       # (S + 1,) targets seen by exactly k sensors
    targets: np.ndarray      # (N, 5) the ground truth counted
    seen: dict               # sensor -> (ids of the targets it saw, its position or None)
    k: np.ndarray            # (N,) how many sensors saw each of `targets`


class StepCounter:
    """The k-histogram of each step, once its ground truth and all S observations are in.

    `mtd report` counts with it over a bag's ground truth and observations;
    the evaluator node counts the same from the world's step record
    (`Snapshot.detection_counts`), and the report checks that both agree.
    `add_truth` and `add_observation` return the CountedStep they complete,
    else None.
    """

    def __init__(self, n_sensors):
        self.n = n_sensors
        self.truth, self.seen = {}, {}

    def add_truth(self, step, targets):
        self.truth[step] = targets
        return self._complete(step)

    def add_observation(self, step, sensor, target_ids, position=None):
        self.seen.setdefault(step, {})[sensor] = (np.asarray(target_ids).astype(np.int64), position)
        return self._complete(step)

    def _complete(self, step):
        seen = self.seen.get(step, {})
        if step not in self.truth or len(seen) < self.n:
            return None
        targets = self.truth.pop(step)
        del self.seen[step]
        k = target_k(targets[:, 0], [ids for ids, _ in seen.values()])
        return CountedStep(step, np.bincount(k, minlength=self.n + 1), targets, seen, k)


@dataclasses.dataclass(frozen=True)
class RunSummary:
    fractions: np.ndarray    # (S + 1,) mean f_k over the steps that had targets
    steps: int               # measured steps
    empty_steps: int         # steps with no target in the area
    A: float                 # mean targets observed by >= 1 sensor per step
    A_norm: float            # mean fraction observed, over steps with targets


def summarize_run(counts):
    """counts: (steps, S + 1) ints, counts[t, k] = targets seen by exactly k sensors at step t."""
    counts = np.asarray(counts, dtype=float)
    present = counts.sum(axis=1)
    valid = present > 0
    if valid.any():
        fractions = (counts[valid] / present[valid, None]).mean(axis=0)
    else:
        fractions = np.full(counts.shape[1], np.nan)
    observed = present - counts[:, 0]
    return RunSummary(fractions=fractions, steps=len(counts), empty_steps=int((~valid).sum()),
                      A=float(observed.mean()) if len(counts) else math.nan,
                      A_norm=float(1.0 - fractions[0]))


@dataclasses.dataclass(frozen=True)
class Aggregate:
    k: np.ndarray            # mean f_k over runs
    ci95: np.ndarray         # half-width of the 95% confidence interval of each f_k
    A: float
    A_ci95: float
    A_norm: float
    runs: int
    steps: int

    def as_dict(self):
        """JSON-ready, rounded to 6 places; an interval that one run cannot give is None."""
        return {'k': [_rounded(v) for v in self.k], 'ci95': [_rounded(v) for v in self.ci95],
                'A': _rounded(self.A), 'A_ci95': _rounded(self.A_ci95),
                'A_norm': _rounded(self.A_norm), 'runs': self.runs, 'steps': self.steps}


def _rounded(value):
    value = float(value)
    return round(value, 6) if math.isfinite(value) else None


def _mean_ci(values):
    values = np.asarray(values, dtype=float)
    n = len(values)
    mean = values.mean(axis=0)
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    sem = values.std(axis=0, ddof=1) / math.sqrt(n)
    return mean, t975(n - 1) * sem


def aggregate(summaries):
    summaries = [s for s in summaries if np.isfinite(s.fractions).all()]
    if not summaries:
        raise ValueError('no run had a target in the area: nothing to average')
    k, ci = _mean_ci([s.fractions for s in summaries])
    a, a_ci = _mean_ci([s.A for s in summaries])
    a_norm, _ = _mean_ci([s.A_norm for s in summaries])
    return Aggregate(k=k, ci95=ci, A=float(a), A_ci95=float(a_ci), A_norm=float(a_norm),
                     runs=len(summaries), steps=summaries[0].steps)
