"""The simulated world: sources, targets, sensors, obstacles, one step at a time.

A step has two halves. `observe()` reports the state at step t: what every
sensor sees and how many sensors see each target. `advance(commands)` moves
the sensors by their commands and the targets by their own rules, and emits
new targets, giving the state at t + 1. The in-process engine and the world
node both drive exactly this class, which is why their runs agree.
"""

import dataclasses
import hashlib
import json

import numpy as np

from . import geometry, geometry_kernels
from .scenario import CASES

#: Columns of a target table: id, x, y, vx, vy (velocity = last displacement).
TARGET_COLUMNS = ('id', 'x', 'y', 'vx', 'vy')


@dataclasses.dataclass
class Snapshot:
    """The state at one step as the sensors and the evaluator get it."""

    step: int
    sensors: np.ndarray        # (S, 2) sensor positions
    targets: np.ndarray        # (N, 5) every target in the area
    seen: np.ndarray           # (S, N) bool, sensor s sees target n

    def visible_targets(self, sensor_id):
        return self.targets[self.seen[sensor_id]]

    def detection_counts(self):
        """counts[k] = number of targets seen by exactly k sensors, k = 0 .. S."""
        per_target = self.seen.sum(axis=0)
        return np.bincount(per_target, minlength=self.seen.shape[0] + 1)


def targets_fingerprint(scenario):
    """A digest of what moves a scenario's targets (everything of it but the sensors and the algorithms)."""
    fields = [scenario.area, geometry.as_segments(scenario.obstacles).tolist(), list(scenario.sources),
              scenario.emission_rate, scenario.target_speed, scenario.source_speed,
              scenario.unknown_target_obstacle, scenario.emission_frame]
    if scenario.unknown_target_wall != 'leave':          # the fingerprints of the worlds before the option stay
        fields.append(scenario.unknown_target_wall)
    return hashlib.sha256(json.dumps(fields).encode()).hexdigest()[:16]


class World:
    """One run's physics, seeded by `rng` (a numpy Generator)."""

    def __init__(self, scenario, case, rng):
        if case not in CASES:
            raise ValueError(f'case must be one of {CASES}, got {case!r}')
        self.scenario = scenario
        self.case = case
        self.rng = rng
        self.obstacles = geometry.as_segments(scenario.obstacles)
        self.sensors = np.array(scenario.sensors, dtype=float)
        self.step_index = 0
        self.next_id = 0
        self.targets = np.zeros((0, 5))
        self.target_wall = np.zeros(0, dtype=int)
        self.target_follow = np.zeros(0)        # unknown case, `follow`: +-1 along the obstacle it skirts, 0 free
        self.source_pos = scenario.source_points()
        frames = [geometry.wall_frame(w, scenario.emission_frame) for w in scenario.sources]
        self.tangent = np.array([f[0] for f in frames])
        self.normal = np.array([f[1] for f in frames])

    def observe(self):
        targets = self.targets
        seen = geometry.visible(self.sensors, targets[:, 1:3], self.scenario.fov, self.obstacles)
        return Snapshot(self.step_index, self.sensors.copy(), targets.copy(), seen)

    def advance(self, commands):
        """Apply one displacement command (dx, dy) per sensor, then move everything else."""
        commands = np.asarray(commands, dtype=float).reshape(self.sensors.shape)
        self._move_sensors(commands)
        self.advance_targets()

    def advance_targets(self):
        """Move the targets and sources and emit new targets: one step, sensors aside.

        Nothing here reads the sensors, so the targets of a run are the same
        whatever the algorithm (engine.target_track relies on it).
        """
        self._move_targets()
        self._move_sources()
        self._emit()
        self.step_index += 1

    def _move_sensors(self, commands):
        """Clamp each command to the speed limit, keep sensors in the area and off obstacles.

        A move that would cross an obstacle slides along the first one it
        meets instead (the move projected on it, kept in the area); if the
        slide crosses something too, the sensor stays put this step.
        """
        if not commands.any():
            return
        self.sensors = geometry_kernels.move_sensors(self.sensors, commands, self.scenario.area,
                                                     self.scenario.sensor_speed, self.obstacles, True)

    def _move_targets(self):
        """Straight lines in the known case; a new heading every step in the unknown case.

        A target whose step would cross an obstacle bounces: its velocity is
        mirrored about the obstacle and it keeps its place for that step.
        In the unknown case with `unknown_target_obstacle: follow` it instead
        walks along the obstacle at its speed, towards the end its drawn
        heading leaned to, and keeps that direction until a drawn step is free
        (it skirts the obstacle instead of waiting behind it; if the walk is
        blocked too it turns back and waits that step). Targets that leave the
        area are gone, except in the unknown case with `unknown_target_wall:
        stay`, where the wall is met like an obstacle under `stay`: the target
        keeps its place for that step (and draws a new heading the next).
        """
        if not len(self.targets):
            return
        t = self.targets
        if self.case == 'unknown':
            theta = self.rng.uniform(0.0, np.pi, size=len(t))
            speed = self.scenario.target_speed
            wall = self.target_wall
            t[:, 3:5] = speed * (np.cos(theta)[:, None] * self.tangent[wall]
                                 + np.sin(theta)[:, None] * self.normal[wall])
        if self.case == 'unknown' and self.scenario.unknown_target_obstacle == 'follow':
            new = self._skirt_obstacles(t)
        else:
            new = geometry.bounce_step(t[:, 1:3], t[:, 3:5], self.obstacles)
        area = self.scenario.area
        inside = (new[:, 0] >= 0) & (new[:, 0] <= area) & (new[:, 1] >= 0) & (new[:, 1] <= area)
        if self.case == 'unknown' and self.scenario.unknown_target_wall == 'stay' and not inside.all():
            new[~inside] = t[~inside, 1:3]
            t[~inside, 3:5] = 0.0
            self.target_follow[~inside] = 0.0
            inside[:] = True
        t[:, 1:3] = new
        self.targets = t[inside]
        self.target_wall = self.target_wall[inside]
        self.target_follow = self.target_follow[inside]

    def _skirt_obstacles(self, t):
        """Unknown case, `follow`: a target whose step meets an obstacle walks along it instead.

        It walks at its speed towards the end of the obstacle its drawn
        heading leaned to, and keeps that direction while its drawn steps stay
        blocked; if the walk is blocked too it turns back and waits the step.
        Returns the new positions; the velocities of `t` become the steps taken.
        """
        if not len(self.obstacles):
            return t[:, 1:3] + t[:, 3:5]
        return geometry_kernels.skirt(t[:, 1:3], t[:, 3:5], self.target_follow, self.obstacles)

    def _move_sources(self):
        """Unknown case: each source random-walks along its wall, reflected at the corners."""
        if self.case != 'unknown' or self.scenario.source_speed == 0:
            return
        area = self.scenario.area
        step = self.rng.uniform(-1.0, 1.0, size=len(self.source_pos)) * self.scenario.source_speed
        pos = self.source_pos + step[:, None] * self.tangent
        pos = np.abs(pos)
        pos = area - np.abs(area - pos)
        self.source_pos = pos

    def _emit(self):
        """Each source emits Poisson(lambda) targets per step.

        The emission angle is uniform on [0, pi], measured into the area from
        the source's wall; the target starts on the wall and moves at the
        target speed.
        """
        counts = self.rng.poisson(self.scenario.emission_rate, size=len(self.source_pos))
        idx = np.repeat(np.arange(len(counts)), counts)
        if not len(idx):
            return
        theta = self.rng.uniform(0.0, np.pi, size=len(idx))
        speed = self.scenario.target_speed
        vel = speed * (np.cos(theta)[:, None] * self.tangent[idx] + np.sin(theta)[:, None] * self.normal[idx])
        ids = self.next_id + np.arange(len(idx))
        self.next_id += len(idx)
        rows = np.column_stack([ids, self.source_pos[idx], vel])
        self.targets = np.vstack([self.targets, rows])
        self.target_wall = np.concatenate([self.target_wall, idx])
        self.target_follow = np.concatenate([self.target_follow, np.zeros(len(idx))])


class ReplayWorld(World):
    """A World whose targets come from a recorded track (engine.target_track) instead of being stepped.

    The sensors move as in World; the track holds the targets of every step
    from `track.first`, exactly as World computed them, so a run on it equals
    the run that steps its own targets.
    """

    def __init__(self, scenario, track):
        super().__init__(scenario, track.case, rng=None)
        self.track = track
        self.step_index = track.first
        self.targets = track.targets(0) if track.steps else np.zeros((0, 5))

    def advance_targets(self):
        self.step_index += 1
        self.targets = self.track.targets(self.step_index - self.track.first)
