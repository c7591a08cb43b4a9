"""The number check shared by scenario fields and algorithm parameters, so both say the same, and the input limits.

Every limit here keeps a run's memory and time bounded whatever a scenario
file or the command line asks for; each is far above what the paper's runs
need (600 x 600 area, 7 sensors, 8 obstacles, 1000 steps).
"""

import math

#: Characters of a value an error message shows: a hostile file must not make the one line a megabyte.
SHOWN = 60

#: Seeds are what numpy's generators accept and a ROS int64 parameter carries: 0 .. 2**63 - 1.
MAX_SEED = 2 ** 63 - 1

#: Sensors of a scenario: the per-step work of every algorithm grows with the square of it.
MAX_SENSORS = 64

#: Measured steps of a run whatever its size: 10^5 s of sim time, many hours of wall time.
MAX_STEPS = 1_000_000

#: Runs of one command: far above the paper's 50, low enough that a typo cannot start a job that never ends.
MAX_RUNS = 10_000

#: Warm-up steps: time only (nothing is kept per warm-up step), so the same bound.
MAX_WARMUP = 1_000_000

#: What a run may keep per measured step, in all: the evaluator's and the launcher's per-step counts.
RUN_MEMORY = 1 << 30

#: What a shared TargetTrack (engine.target_track) may hold: every measured step's targets, about 1 kB a step
#: in the paper's runs (1 MB a run; twice that while it is built); a run too long or too crowded for it steps
#: its own targets instead.
TRACK_MEMORY = 1 << 27


def short(value):
    """repr(value) cut to SHOWN characters with an ellipsis, for one-line messages."""
    text = repr(value)
    return text if len(text) <= SHOWN else text[:SHOWN - 3] + '...'


def step_bytes(n_sensors):
    """Bytes a run keeps per measured step, an upper estimate.

    The evaluator holds a numpy row of S + 1 counts per step in a dict, then
    the same as Python lists and JSON text for its summary, which the
    launcher parses again; measured with tracemalloc that is about
    500 + 70 (S + 1) bytes, the in-process engine keeps 8 (S + 2).
    """
    return 600 + 90 * (n_sensors + 1)


def max_steps(n_sensors):
    """The most measured steps a run of `n_sensors` sensors may have: RUN_MEMORY and MAX_STEPS."""
    return min(MAX_STEPS, RUN_MEMORY // step_bytes(n_sensors))


def steps_problem(steps, n_sensors):
    """Why `steps` measured steps are too many for `n_sensors` sensors (one line), or None."""
    limit = max_steps(n_sensors)
    if steps > limit:
        return (f'{steps} steps are more than a run may keep: at most {limit} with {n_sensors} sensors '
                f'({step_bytes(n_sensors)} bytes a step, {RUN_MEMORY >> 20} MiB in all)')
    return None


def number_problem(value, kind=float, positive=True, allow_zero=False, low=None, high=None):
    """What is wrong with `value` as a number of `kind` (one line), or None when nothing is.

    `low` and `high` are inclusive bounds, checked after finiteness and sign.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f'must be a number, got {type(value).__name__} {short(value)}'
    if kind is int and not (isinstance(value, int) or float(value).is_integer()):
        return f'must be a whole number, got {short(value)}'
    if isinstance(value, int) and not -2 ** 1000 < value < 2 ** 1000:
        return f'is out of range, got {short(value)}'
    if not math.isfinite(value):
        return f'must be finite, got {short(value)}'
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        return f'must be {"non-negative" if allow_zero else "positive"}, got {short(value)}'
    if low is not None and value < low:
        return f'must be at least {_bound(low)}, got {short(value)}'
    if high is not None and value > high:
        return f'must be at most {_bound(high)}, got {short(value)}'
    return None


def _bound(x):
    return str(x) if isinstance(x, int) else f'{x:g}'
