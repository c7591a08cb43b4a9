"""Parker's force-based observation (A-CMOMMT, Autonomous Robots 2002), with obstacles.

Paper, section III.B: each sensor sums piecewise-linear force vectors and
moves along the resultant. Sensor-target forces attract it to the targets
in its FOV; sensor-sensor forces push it away from nearby sensors so that
fewer targets are seen twice; both vanish beyond a cut-off. The extension
to obstacles (Fig. 2) adds a sensor-obstacle force with the same profile as
the sensor-sensor force, taken from the nearest point of the segment, and
sensors cannot see over obstacles (the world already hides those targets:
only `Observation.targets` is used).

Force profiles (positive = towards, negative = away), d the distance:

- sensor-target: -1 + d/do1 on [0, do1], rising 0 -> 1 on (do1, do2],
  1 up to do3 (the sensing range), falling to 0 at the predictive-tracking
  range do4, 0 beyond;
- sensor-sensor and sensor-obstacle: -1 up to dr1, rising to 0 at dr2,
  0 beyond.

Distances scale with the FOV. The public parameter set is
do1 : do2 : do3 = 4 : 8 : 30 and dr1 : dr2 = 12.5 : 20 for a sensing range
of 30, so every cut-off here is a fraction of the sensing range
`Fov.reach` (the half side of a square FOV, the radius of a circular one): do1 = 4/30, do2 = 8/30, do3 = 1,
dr1 = 12.5/30, dr2 = 20/30. The predictive-tracking range has no published
ratio in that set; do4 = 1.6 follows a public A-CMOMMT baseline
(sensing 1.25, predictive 2) and reaches past the FOV's corners
(sqrt(2) = 1.41), so the corner targets a square FOV sees feel a weaker pull.

Weighting. The paper says the forces are weighted by hand-tuned factors
(`w_target`, `w_sensor`, `w_obstacle`). A-CMOMMT also weights each target:
its pull drops when another robot already observes it. Cooperation here is
implicit, so a sensor cannot know what the others see; it infers it from
their broadcast positions (step t - 1): a target inside a peer's FOV square
pulls with `w_shared` instead of 1. Line of sight is ignored in that guess.
The unweighted `Local` baseline (local.py) drops all of this.

Motion. The command points along the resultant; its length is
sensor_speed * min(1, |F|), so the sensor settles where the forces balance
(near do1 from a lone target) instead of oscillating. With no target in
view there is no attraction and the sensor wanders like `random`: a random
heading (from `self.rng`) kept until it is blocked or, with probability
`turn_probability` per step, replaced; the repulsions still act on it.
"""

import numpy as np

from .. import geometry
from ..packets import PeerMessage
from . import parker_kernels
from .base import Algorithm, unit, was_blocked

#: The profiles' corners: force at 0, do1, do2, do3, do4 (sensor-target) and at 0, dr1, dr2 (repulsive).
TARGET_FORCES = np.array([-1.0, 0.0, 1.0, 1.0, 0.0])
REPULSIVE_FORCES = np.array([-1.0, -1.0, 0.0])


def target_force(d, do1, do2, do3, do4):
    """Sensor-target force magnitude at distances d (positive attracts)."""
    return parker_kernels.profile(np.asarray(d, dtype=float), np.array([0.0, do1, do2, do3, do4]), TARGET_FORCES)


def repulsive_force(d, dr1, dr2):
    """Sensor-sensor and sensor-obstacle force magnitude at distances d (negative repels)."""
    return parker_kernels.profile(np.asarray(d, dtype=float), np.array([0.0, dr1, dr2]), REPULSIVE_FORCES)


class Parker(Algorithm):
    name = 'parker'
    cooperation = 'implicit'
    shares = ('position',)
    defaults = {
        'do1': 4.0 / 30.0,       # fractions of the sensing range fov / 2
        'do2': 8.0 / 30.0,
        'do3': 1.0,
        'do4': 1.6,
        'dr1': 12.5 / 30.0,
        'dr2': 20.0 / 30.0,
        'w_target': 1.0,
        'w_sensor': 1.0,
        'w_obstacle': 1.0,
        'w_shared': 0.25,        # a target's pull when a peer's FOV covers it
        'turn_probability': 0.05,
    }
    #: Parker's weighting on; `Local` switches it off.
    weighted = True

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        self.fov = geometry.as_fov(info.fov)
        reach = self.fov.reach
        self.do = tuple(params[k] * reach for k in ('do1', 'do2', 'do3', 'do4'))
        self.dr = (params['dr1'] * reach, params['dr2'] * reach)
        self.target_corners = np.array([0.0, *self.do])
        self.repulsive_corners = np.array([0.0, *self.dr])
        if self.weighted:
            self.w_target, self.w_sensor = params['w_target'], params['w_sensor']
            self.w_obstacle, self.w_shared = params['w_obstacle'], params['w_shared']
        else:
            self.w_target = self.w_sensor = self.w_obstacle = self.w_shared = 1.0
        self.obstacles = geometry.as_segments(info.obstacles)
        # Boxes around each obstacle out to dr2: a cheap test of which can push at all.
        lo = np.minimum(self.obstacles[:, 0:2], self.obstacles[:, 2:4]) - self.dr[1]
        hi = np.maximum(self.obstacles[:, 0:2], self.obstacles[:, 2:4]) + self.dr[1]
        self.obstacle_box = (lo, hi)
        self.heading = None
        self.last = None

    def decide(self, obs):
        pos = obs.position
        peers = np.array([m.position for m in obs.peers], dtype=float).reshape(-1, 2)
        repulsion = self.w_sensor * self.sensor_force(pos, peers) + self.w_obstacle * self.obstacle_force(pos)
        if len(obs.targets):
            force = self.w_target * self.attraction(pos, obs.targets[:, 1:3], peers) + repulsion
            norm = float(np.hypot(force[0], force[1]))
            command = self.info.sensor_speed * min(1.0, norm) * unit(force)
        else:
            command = self.info.sensor_speed * unit(self.wander(pos) + repulsion)
        self.last = (pos.copy(), command)
        return command

    def message(self, obs):
        """Position only: the sensor-sensor force needs nothing else (implicit cooperation)."""
        return PeerMessage(self.sensor_id, step=obs.step, position=(float(obs.position[0]), float(obs.position[1])))

    def attraction(self, pos, targets, peers):
        """Sum of the sensor-target forces, each target weighted by `target_weights`."""
        return parker_kernels.force_sum(pos, targets, self.target_corners, TARGET_FORCES,
                                        self.target_weights(targets, peers))

    def target_weights(self, targets, peers):
        """A-CMOMMT's per-target weight: `w_shared` for targets a peer's FOV probably covers."""
        if not len(peers) or self.w_shared == 1.0:
            return None
        return parker_kernels.shared_weights(targets, peers, self.fov.shape == 'square', self.fov.reach,
                                             self.fov.reach ** 2, self.w_shared)

    def sensor_force(self, pos, peers):
        """Sum of the sensor-sensor forces from the peers' last broadcast positions."""
        return parker_kernels.force_sum(pos, peers, self.repulsive_corners, REPULSIVE_FORCES, None)

    def obstacle_force(self, pos):
        """Sum of the sensor-obstacle forces, from the nearest point of each segment (Fig. 2).

        Only the obstacles whose box out to dr2 holds the sensor can push at all.
        """
        lo, hi = self.obstacle_box
        nearest = parker_kernels.nearest_points(pos, self.obstacles, lo, hi)
        return parker_kernels.force_sum(pos, nearest, self.repulsive_corners, REPULSIVE_FORCES, None)

    def wander(self, pos):
        """Unit vector of the wander heading, renewed when blocked or at random."""
        if self.heading is None or was_blocked(self.last, pos) or self.rng.random() < self.params['turn_probability']:
            self.heading = self.rng.uniform(0.0, 2.0 * np.pi)
        return np.array([np.cos(self.heading), np.sin(self.heading)])
