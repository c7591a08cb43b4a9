"""Parker's `Fixed` baseline: the sensor never moves."""

import numpy as np

from .base import Algorithm


class Stationary(Algorithm):
    name = 'stationary'
    compiled = False

    def decide(self, obs):
        return np.zeros(2)
