"""The one interface every algorithm implements: the public API of bundled and plugin algorithms alike.

An algorithm instance drives one sensor. Each step it gets an `Observation`
holding only what that sensor may know, and returns a displacement command;
afterwards it may hand back one `PeerMessage` for the other sensors, which
they receive with their next observation. That one-step delay is the same
in the in-process engine and over DDS, so both give the same run.
docs/writing-an-algorithm.md says what an algorithm may know and send, and
how a package registers one (`plugins`).
"""

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class WorldInfo:
    """What every sensor knows before the run: the map and the sensing model."""

    area: float
    fov: float
    sensor_speed: float
    target_speed: float
    obstacles: np.ndarray          # (M, 4) segments
    n_sensors: int
    source_points: np.ndarray      # (K, 2) nominal source positions (Krishna's assumed statistics)
    source_walls: tuple            # their walls
    emission_rate: float           # assumed lambda per source
    emission_frame: str = 'wall'   # what emission angles are measured from (scenario.wall_frame)

    @classmethod
    def from_scenario(cls, scenario):
        return cls(area=scenario.area, fov=scenario.fov, sensor_speed=scenario.sensor_speed,
                   target_speed=scenario.target_speed, obstacles=scenario.obstacles,
                   n_sensors=scenario.n_sensors, source_points=scenario.source_points(),
                   source_walls=scenario.sources, emission_rate=scenario.emission_rate,
                   emission_frame=scenario.emission_frame)


@dataclasses.dataclass(frozen=True)
class Observation:
    """What one sensor knows at one step."""

    step: int
    sensor_id: int
    position: np.ndarray           # (2,) its own position
    targets: np.ndarray            # (N, 5) id, x, y, vx, vy of the targets it sees
    peers: tuple = ()              # PeerMessages the others sent after the previous step


class Algorithm:
    """Base class: subclasses set the class attributes and implement `decide`.

    `cooperation` is 'none', 'implicit' or 'explicit'; `shares` names what
    the sensor puts in its PeerMessage ('position', 'plan', 'targets'); an
    empty `shares` means it sends nothing at all. `defaults` are the tunable
    parameters, overridable per scenario; `ranges` bounds any of them,
    `{parameter: (low, high)}` inclusive, None for an open side. `compiled`
    says whether `decide` may call compiled kernels: an agent node then loads
    numba before it joins a run, not in its first timed step.
    """

    name = ''
    cooperation = 'none'
    shares = ()
    defaults = {}
    ranges = {}
    compiled = True

    def __init__(self, sensor_id, info, params, rng):
        self.sensor_id = sensor_id
        self.info = info
        self.params = params
        self.rng = rng

    def decide(self, obs):
        """Return the displacement (dx, dy) wanted for this step."""
        raise NotImplementedError

    def message(self, obs):
        """The PeerMessage to broadcast after `decide`, or None."""
        return None


def unit(vector):
    norm = float(np.hypot(vector[0], vector[1]))
    return np.zeros(2) if norm < 1e-12 else np.asarray(vector, dtype=float) / norm


def was_blocked(last, position, ignore_below=0.0):
    """The last command was cut to less than half by an obstacle or the wall: time for a new heading.

    `last` is the (position, command) of the step before, None on the first
    step; a command no longer than `ignore_below` never counts as blocked.
    """
    if last is None:
        return False
    wanted = float(np.hypot(*last[1]))
    return wanted > ignore_below and float(np.hypot(*(position - last[0]))) < 0.5 * wanted
