"""The algorithm registry: one module per algorithm, one name each, and their parameters.

`REGISTRY` holds the bundled algorithms and the plugins installed under the
`mtd.algorithms` entry points (`plugins`), loaded the first time it is read.
"""

import collections.abc
import math

from ..checks import SHOWN, number_problem, short
from .base import Algorithm, Observation, WorldInfo
from .krishna import Krishna
from .local import Local
from .parker import Parker
from .plugins import AlgorithmError
from .plugins import load as load_plugins
from .policy import Policy, weights_problem
from .random_walk import RandomWalk
from .sj import SukhatmeJung
from .stationary import Stationary

BUNDLED = {cls.name: cls for cls in (Stationary, RandomWalk, Krishna, Parker, Local, SukhatmeJung, Policy)}


class Registry(collections.abc.Mapping):
    """{name: Algorithm class}: the bundled ones, then the plugins, looked up once on first use."""

    def __init__(self, bundled):
        self._bundled = bundled
        self._all = None
        self._broken = {}

    def _load(self):
        if self._all is None:
            plugins, self._broken = load_plugins(self._bundled)
            self._all = {**self._bundled, **plugins}
        return self._all

    def __getitem__(self, name):
        return self._load()[name]

    def __iter__(self):
        return iter(self._load())

    def __len__(self):
        return len(self._load())

    def broken(self):
        """{name: one line} of the installed plugins that could not be loaded."""
        self._load()
        return dict(self._broken)

    def get_class(self, name):
        """The class of algorithm `name`; AlgorithmError (one line) for a broken plugin or an unknown name."""
        if name in self:
            return self[name]
        if isinstance(name, str) and name in self._broken:
            raise AlgorithmError(self._broken[name])
        raise AlgorithmError(f'unknown algorithm {short(name)} (known: {", ".join(sorted(self))})')


REGISTRY = Registry(BUNDLED)

#: The three compared in the paper, in its order; the rest are baselines.
PAPER_ALGORITHMS = ('krishna', 'parker', 'sj')


class ParameterError(ValueError):
    """An algorithm parameter block is wrong: `field` names it, `problem` says what is wrong."""

    def __init__(self, field, problem):
        super().__init__(f'field {field!r}: {problem}')
        self.field, self.problem = field, problem


def make_algorithm(name, sensor_id, info, params, rng):
    return REGISTRY.get_class(name)(sensor_id, info, params, rng)


_PROBABILITY = (0.0, 1.0)
_WEIGHT = (0.0, 100.0)
_FRACTION_OF_REACH = (0.0, 10.0)
#: (low, high) of every numeric parameter, inclusive: the ranges in which each means what its algorithm says
#: and keeps a step's work bounded. Cross-field limits (lattice and grid sizes) are in `_scale_problem`.
RANGES = {
    'random': {'turn_probability': _PROBABILITY},
    'krishna': {'horizon': (1, 20), 'cell': (0.0, None), 'density_cell': (0.0, None), 'overlap_penalty': (0.0, 1.0),
                'transit_samples': (1, 200_000), 'rays': (1, 200_000)},
    'parker': {**{k: _FRACTION_OF_REACH for k in ('do1', 'do2', 'do3', 'do4', 'dr1', 'dr2')},
               **{k: _WEIGHT for k in ('w_target', 'w_sensor', 'w_obstacle', 'w_shared')},
               'turn_probability': _PROBABILITY},
    'sj': {'region_cell': (0.0, 100.0), 'min_region': (0.0, 10.0), 'hop_cost': _WEIGHT, 'margin': _WEIGHT,
           'replan_probability': _PROBABILITY, 'keep': _FRACTION_OF_REACH, 'shared_weight': _WEIGHT,
           'repel_range': _FRACTION_OF_REACH, 'w_repel': _WEIGHT, 'turn_probability': _PROBABILITY},
}
RANGES['local'] = {k: RANGES['parker'][k] for k in Local.defaults}
RANGES['sj']['memory'] = (0.0, 1e6)
#: The values a text parameter may take, where it names a choice (any other text parameter is a free text: a file name).
CHOICES = {'sj': {'urgency': ('surplus', 'ratio'), 'remember': ('max', 'seen'), 'peers': ('use', 'ignore')}}
#: Parker's cut-offs are the corners of piecewise-linear profiles: each at most the next.
ORDERED = {'parker': (('do1', 'do2', 'do3', 'do4'), ('dr1', 'dr2')), 'local': (('do1', 'do2', 'do3', 'do4'), ('dr1', 'dr2'))}
#: Krishna's lattice nodes and density cells per side, SJ's grid cells per side.
MAX_LATTICE_ACROSS = 1000
MAX_DENSITY_CELLS_ACROSS = 100
MAX_SJ_CELLS_ACROSS = 50


def check_algorithm_params(algorithms, area=None, fov=None, sensor_speed=None, n_sensors=None):
    """Check a scenario's `algorithms` block: known names and parameters, values of the defaults' types in RANGES.

    With the scenario's `area`, `fov` and `sensor_speed`, the sizes the
    parameters give the algorithms' lattices and grids are checked too; the
    policy's weights file is read, and with `n_sensors` fitted to the scenario.
    """
    for name, params in algorithms.items():
        if not isinstance(name, str) or name not in REGISTRY:
            raise ParameterError(f'algorithms.{_name(name)}', f'unknown algorithm (known: {", ".join(sorted(REGISTRY))})')
        if not isinstance(params, dict):
            raise ParameterError(f'algorithms.{name}', f'must be a mapping of parameters, got {type(params).__name__}')
        defaults = REGISTRY[name].defaults
        for key, value in params.items():
            field = f'algorithms.{name}.{_name(key)}'
            if not isinstance(key, str) or key not in defaults:
                raise ParameterError(field, f'unknown parameter (known: {", ".join(sorted(defaults)) or "none"})')
            ranges = RANGES.get(name) or getattr(REGISTRY[name], 'ranges', {})
            allowed = CHOICES.get(name, {}).get(key)
            if allowed is not None:
                if value not in allowed:
                    raise ParameterError(field, f'must be one of {", ".join(allowed)}, got {short(value)}')
                continue
            _check_value(field, value, type(defaults[key]), ranges.get(key, (None, None)))
        merged = {**defaults, **params}
        for chain in ORDERED.get(name, ()):
            for a, b in zip(chain, chain[1:]):
                if merged[a] > merged[b]:
                    raise ParameterError(f'algorithms.{name}.{a}', f'must be at most {b} ({merged[b]:g}), got {merged[a]:g}')
        if area is not None:
            problem = _scale_problem(name, merged, area, fov, sensor_speed)
            if problem:
                raise ParameterError(*problem)
        if name == 'policy':
            problem = weights_problem(merged['weights'], n_sensors)
            if problem:
                raise ParameterError('algorithms.policy.weights', problem)


def _name(key):
    """A field name for a message: a string as it is (cut), anything else as its repr (cut)."""
    return (key if len(key) <= SHOWN else key[:SHOWN - 3] + '...') if isinstance(key, str) else short(key)


def _scale_problem(name, p, area, fov, sensor_speed):
    """(field, problem) when the parameters make a lattice or grid too large or too coarse for the scenario."""
    if name == 'krishna':
        top = sensor_speed / math.sqrt(2.0)
        cell = p['cell'] or top
        if not area / MAX_LATTICE_ACROSS <= cell <= top + 1e-9:
            why = 'sensor_speed / sqrt(2) so that a diagonal is one step' if cell > top else \
                f'area / {MAX_LATTICE_ACROSS}, at most {MAX_LATTICE_ACROSS} lattice nodes across'
            return 'algorithms.krishna.cell', f'{cell:g} is not in [{area / MAX_LATTICE_ACROSS:g}, {top:g}] ({why})'
        if not area / MAX_DENSITY_CELLS_ACROSS <= p['density_cell'] <= area:
            return ('algorithms.krishna.density_cell', f'must be in [{area / MAX_DENSITY_CELLS_ACROSS:g}, {area:g}] '
                    f'(at most {MAX_DENSITY_CELLS_ACROSS} density cells across), got {p["density_cell"]:g}')
    if name == 'sj':
        cells = area / (p['region_cell'] * fov.width) if p['region_cell'] > 0 else math.inf
        if cells > MAX_SJ_CELLS_ACROSS + 0.5:
            return ('algorithms.sj.region_cell', f'{p["region_cell"]:g} FOVs makes {cells:.0f} grid cells across the '
                    f'area, at most {MAX_SJ_CELLS_ACROSS} are allowed')
    return None


#: The longest text parameter (a file name).
MAX_TEXT = 4096


def _check_value(field, value, expected, bounds):
    if expected is str:
        if not isinstance(value, str) or len(value) > MAX_TEXT or '\0' in value:
            raise ParameterError(field, f'must be a text of at most {MAX_TEXT} characters, got {short(value)}')
        return
    if expected is bool:
        if not isinstance(value, bool):
            raise ParameterError(field, f'must be true or false, got {short(value)}')
        return
    low, high = bounds
    problem = number_problem(value, expected, positive=False, low=low, high=high)
    if problem:
        raise ParameterError(field, problem)


def algorithm_params(scenario, name):
    """An algorithm's defaults overridden by the scenario's `algorithms.<name>` block."""
    params = dict(REGISTRY[name].defaults)
    for key, value in scenario.algorithms.get(name, {}).items():
        params[key] = type(params[key])(value)
    return params


__all__ = ['Algorithm', 'Observation', 'WorldInfo', 'REGISTRY', 'BUNDLED', 'PAPER_ALGORITHMS', 'ParameterError',
           'AlgorithmError', 'make_algorithm', 'check_algorithm_params', 'algorithm_params']
