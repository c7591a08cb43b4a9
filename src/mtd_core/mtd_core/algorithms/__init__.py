"""The algorithm registry: one module per algorithm, one name each."""

from .base import Algorithm, Observation, WorldInfo
from .krishna import Krishna
from .local import Local
from .parker import Parker
from .random_walk import RandomWalk
from .sj import SukhatmeJung
from .stationary import Stationary

REGISTRY = {cls.name: cls for cls in (Stationary, RandomWalk, Krishna, Parker, Local, SukhatmeJung)}

#: The three compared in the paper, in its order; the rest are baselines.
PAPER_ALGORITHMS = ('krishna', 'parker', 'sj')


def make_algorithm(name, sensor_id, info, params, rng):
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ValueError(f'unknown algorithm {name!r} (known: {", ".join(sorted(REGISTRY))})') from None
    return cls(sensor_id, info, params, rng)


__all__ = ['Algorithm', 'Observation', 'WorldInfo', 'REGISTRY', 'PAPER_ALGORITHMS', 'make_algorithm']
