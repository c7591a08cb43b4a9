"""Algorithms from other packages: the `mtd.algorithms` entry-point group.

A package registers a class with, in its pyproject.toml,

    [project.entry-points."mtd.algorithms"]
    greedy = "mtd_greedy:GreedyFollower"

and `greedy` is then an algorithm everywhere a bundled one is. A plugin is
someone else's code: it is loaded on first use, checked against the
interface of `base.Algorithm`, and run inside a `Guarded` wrapper that turns
whatever it does wrong into one `AlgorithmError` line naming it. A plugin
that fails leaves the bundled algorithms and the other plugins working.
"""

import importlib.metadata
import math
import re

import numpy as np

from ..packets import PeerMessage
from .base import Algorithm

GROUP = 'mtd.algorithms'
COOPERATION = ('none', 'implicit', 'explicit')
#: What a PeerMessage may carry besides the sender's position, by the name an algorithm declares in `shares`.
SHAREABLE = ('position', 'plan', 'targets')
#: An algorithm name travels in file names, ROS parameters and bag metadata.
NAME = re.compile(r'[a-z][a-z0-9_]{0,31}\Z')


class AlgorithmError(ValueError):
    """A plugin algorithm that cannot be loaded, breaks the interface, or failed while running: one line."""


def _one_line(exc):
    text = ' '.join(str(exc).split()) or type(exc).__name__
    text = text if len(text) <= 200 else text[:197] + '...'
    return f'{type(exc).__name__}: {text}'


def _origin(entry_point):
    dist = entry_point.dist
    where = f' from {dist.name} {dist.version}' if dist is not None else ''
    return f'plugin algorithm {entry_point.name!r} ({entry_point.value}{where})'


def interface_problem(name, cls):
    """What is wrong with `cls` as the algorithm `name`, or None."""
    if not (isinstance(cls, type) and issubclass(cls, Algorithm)):
        what = f'{cls.__module__}.{cls.__qualname__}' if isinstance(cls, type) else type(cls).__name__
        return f'gives {what:.60}, not a subclass of mtd_core.algorithms.base.Algorithm'
    if cls.name != name:
        return f'its class says name = {cls.name!r}, the entry point says {name!r}: they must be the same'
    if cls.decide is Algorithm.decide:
        return 'does not implement decide(obs)'
    if cls.cooperation not in COOPERATION:
        return f'cooperation must be one of {", ".join(COOPERATION)}, got {cls.cooperation!r:.40}'
    if not (isinstance(cls.shares, (tuple, list)) and set(cls.shares) <= set(SHAREABLE)):
        return f'shares must be a tuple of {", ".join(SHAREABLE)}, got {cls.shares!r:.60}'
    if not isinstance(cls.defaults, dict):
        return f'defaults must be a dict of parameters, got {type(cls.defaults).__name__}'
    for key, value in cls.defaults.items():
        if not (isinstance(key, str) and NAME.match(key)) or type(value) not in (bool, int, float):
            return f'defaults must map names to true/false, int or float, got {key!r:.40}: {value!r:.40}'
    ranges = getattr(cls, 'ranges', {})
    if not isinstance(ranges, dict) or set(ranges) - set(cls.defaults) or not all(
            isinstance(r, tuple) and len(r) == 2 for r in ranges.values()):
        return 'ranges must map parameters of defaults to (low, high) pairs'
    if not isinstance(cls.compiled, bool):
        return f'compiled must be True or False, got {cls.compiled!r:.40}'
    return None


def load(bundled):
    """({name: class}, {name: problem}) of the installed plugins; a name the bundled algorithms hold is refused."""
    found, broken = {}, {}
    for entry_point in importlib.metadata.entry_points(group=GROUP):
        name, origin = entry_point.name, _origin(entry_point)
        if not NAME.match(name):
            broken[name] = f'{origin}: the name must be 1 to 32 of a-z, 0-9 and _, starting with a letter'
            continue
        if name in bundled or name in found:
            broken.setdefault(f'{name} ({entry_point.value})', f'{origin}: the name {name!r} is taken by '
                              f'{"a bundled algorithm" if name in bundled else "another plugin"}')
            continue
        try:
            cls = entry_point.load()
        except (Exception, SystemExit) as exc:   # someone else's import may raise anything
            broken[name] = f'{origin} does not import: {_one_line(exc)}'
            continue
        problem = interface_problem(name, cls)
        if problem:
            broken[name] = f'{origin} {problem}'
        else:
            found[name] = _guarded(cls, origin)
    return found, broken


def _guarded(cls, origin):
    """A subclass of the plugin's class whose decide and message are checked: the plugin's own class, still."""
    return type(cls.__name__, (Guarded, cls), {'origin': origin, '__module__': cls.__module__})


class Guarded:
    """Checks at run time what a plugin returns: a finite displacement, a message it may send."""

    origin = ''

    def __init__(self, sensor_id, info, params, rng):
        try:
            super().__init__(sensor_id, info, params, rng)
        except Exception as exc:
            raise AlgorithmError(f'{self.origin} failed to start (sensor {sensor_id}): {_one_line(exc)}') from None

    def decide(self, obs):
        try:
            command = np.asarray(super().decide(obs), dtype=float)
        except Exception as exc:
            raise self._failed('decide', obs, _one_line(exc)) from None
        if command.shape != (2,) or not np.isfinite(command).all():
            raise self._failed('decide', obs, f'returned {command.tolist()!r:.80}, not a finite (dx, dy)')
        return command

    def message(self, obs):
        try:
            msg = super().message(obs)
        except Exception as exc:
            raise self._failed('message', obs, _one_line(exc)) from None
        if msg is None:
            return None
        try:
            problem = self._message_problem(msg, obs)
        except (TypeError, ValueError) as exc:
            problem = f'sent a malformed PeerMessage ({_one_line(exc)})'
        if problem:
            raise self._failed('message', obs, problem)
        return msg

    def _message_problem(self, msg, obs):
        if not isinstance(msg, PeerMessage):
            return f'returned {type(msg).__name__}, not a PeerMessage or None'
        if not self.shares:
            return 'sent a message, but its class declares shares = () (it sends nothing)'
        if msg.sensor_id != obs.sensor_id or msg.step != obs.step:
            return (f'sent a message as sensor {msg.sensor_id} at step {msg.step}; it is sensor {obs.sensor_id} '
                    f'at step {obs.step}')
        for part, rows in (('targets', msg.targets), ('plan', msg.plan)):
            if len(rows) and part not in self.shares:
                return f'sent {part}, which its class does not declare in shares {tuple(self.shares)}'
        numbers = [*msg.position, *msg.goal, *np.asarray(msg.targets, dtype=float).ravel(),
                   *np.asarray(msg.plan, dtype=float).ravel()]
        if not all(math.isfinite(v) for v in numbers):
            return 'sent a message with a number that is not finite'
        return None

    def _failed(self, where, obs, what):
        return AlgorithmError(f'{self.origin} failed in {where}() at step {obs.step}, sensor {obs.sensor_id}: {what}')
