"""Greedy: each sensor heads for the nearest target it sees, and wanders when it sees none.

No cooperation at all: two sensors that see the same target both follow it.
It is the smallest algorithm that uses what a sensor may know (its own
position and the targets in its field of view) and the world's map.
"""

import numpy as np

from mtd_core.algorithms.base import Algorithm, was_blocked


class GreedyFollower(Algorithm):
    name = 'greedy'                 # the entry point's name in pyproject.toml
    cooperation = 'none'
    shares = ()                     # it sends its peers nothing
    defaults = {'turn_probability': 0.05, 'stand_off': 0.0}
    ranges = {'turn_probability': (0.0, 1.0), 'stand_off': (0.0, 100.0)}
    compiled = False                # it runs no numba kernel: its agents need not load numba

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        self.heading = None
        self.last = None            # (position, command) of the step before

    def decide(self, obs):
        if len(obs.targets):
            command = self.follow(obs.position, obs.targets)
        else:
            command = self.wander(obs.position)
        self.last = (obs.position.copy(), command)
        return command

    def follow(self, position, targets):
        """Up to full speed towards the nearest target, stopping `stand_off` short of it."""
        offsets = targets[:, 1:3] - position
        distances = np.hypot(offsets[:, 0], offsets[:, 1])
        nearest = int(np.argmin(distances))
        wanted = max(0.0, distances[nearest] - self.params['stand_off'])
        if distances[nearest] < 1e-9:
            return np.zeros(2)
        step = min(wanted, self.info.sensor_speed)
        return step * offsets[nearest] / distances[nearest]

    def wander(self, position):
        """Full speed on a heading kept until blocked, or changed at random now and then."""
        turn = self.rng.random() < self.params['turn_probability']
        if self.heading is None or turn or was_blocked(self.last, position):
            self.heading = self.rng.uniform(0.0, 2.0 * np.pi)
        return self.info.sensor_speed * np.array([np.cos(self.heading), np.sin(self.heading)])
