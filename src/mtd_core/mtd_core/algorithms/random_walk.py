"""Parker's `Random` baseline: full speed on a random heading.

The sensor keeps its heading until it is blocked (it moved less than half
of what it asked) or, with probability `turn_probability` per step, picks a
new one uniformly at random.
"""

import numpy as np

from .base import Algorithm, was_blocked


class RandomWalk(Algorithm):
    name = 'random'
    compiled = False
    defaults = {'turn_probability': 0.05}

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        self.heading = None
        self.last = None

    def decide(self, obs):
        blocked = was_blocked(self.last, obs.position)
        turn = self.rng.random() < self.params['turn_probability']
        if self.heading is None or blocked or turn:
            self.heading = self.rng.uniform(0.0, 2.0 * np.pi)
        command = self.info.sensor_speed * np.array([np.cos(self.heading), np.sin(self.heading)])
        self.last = (obs.position.copy(), command)
        return command
