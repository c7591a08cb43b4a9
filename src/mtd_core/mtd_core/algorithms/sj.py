"""Sukhatme and Jung's region-based cooperative tracking.

B. Jung and G. S. Sukhatme, "A region-based approach for cooperative
multi-target tracking in a structured environment", IROS 2002, and
"Tracking targets using multiple robots: the effect of environment
occlusion", Autonomous Robots 13(3), 2002; the compared paper's section
III.C. The environment is split into disjoint regions by topological
landmarks (sj_regions.py); a target density and a sensor density are kept
per region; a coarse deployment controller sends sensors toward regions of
higher target density, and inside a region a sensor moves toward the
centre of gravity of the targets it detects. Cooperation is explicit: every
sensor broadcasts what it sees. The compared paper uses the algorithm
unchanged with obstacles, because its regions already come from them.

Where the sources give no formula, these are the choices made here (each
listed in docs/model.md):

Densities. Targets reported in a region: the sensor's own view plus the
peers' packets of the previous step, de-duplicated by target id (own view
first: it is one step fresher). A peer counts as a sensor in the region it
is in and in the region of its goal (both, when it is on its way). Both are
divided by the region's area and expressed per FOV area (`Fov.area`), so the
urgency reads as "surplus targets per field of view":

    U(r) = area(FOV) * (N_T(r) - N_R(r) - 1) / area(r),

N_R counting the others and the -1 the sensor itself, as if it were in r,
so that every region, its own included, is scored the same way.

Coarse deployment. The sensor commits to a goal region; it switches to
argmax_r U(r) - c * hops(here, r) only when that beats the goal's own value
by the margin delta (hysteresis against flickering reports). It reconsiders
at random, with probability `replan_probability` per step, and at once when
the targets it sees have all left its goal region: sensors that all re-plan
every step on the same one-step-old packets swap goals in lock-step (seen in
the standard case, A -> B -> A every step), and the random timing breaks
that symmetry. It travels along the region graph's BFS path, aiming each
time at the midpoint of the free boundary it shares with the next region
(slightly inside it). Regions are convex except where slivers were merged,
so a straight move rarely meets an obstacle; when it would, the sensor
rounds the obstacle's end.

Inside the goal region. With targets of the goal region in view, the
sensor keeps `keep` sensing ranges from their centre of gravity, with a
short-range repulsion from teammates (their broadcast positions). Targets a
peer also reported weigh `shared_weight` in that centre: the broadcast is
what lets SJ avoid watching the same target twice. Targets in view in the
goal region are followed directly even from a neighbouring region: they are
in line of sight, so the straight path to them is free.

No targets known anywhere: U then only counts sensors, so sensors spread to
the emptiest, largest regions, and inside its region a sensor wanders (a
random heading kept for a while, turned back before it leaves the region)
to find targets.

Without the broadcast (`peers: ignore`, the ablation of the paper's reason
for SJ's lead; not a default) a sensor decides as if no packet had come: its
densities hold only what it sees itself, and no teammate repels it or weighs
down a shared target. It still sends its position and goal, without targets,
because the agents of a distributed run step together on every live peer's
message.
"""

import dataclasses

import numpy as np

from .. import geometry
from ..packets import PeerMessage
from .base import Algorithm, unit, was_blocked
from .sj_regions import build_regions


class SukhatmeJung(Algorithm):
    name = 'sj'
    cooperation = 'explicit'
    shares = ('position', 'targets')
    defaults = {
        'region_cell': 3.0,      # grid cell side, in FOVs
        'min_region': 0.5,       # regions thinner than this many FOVs are merged
        'hop_cost': 0.02,        # c, urgency units (targets per FOV area) per hop
        'margin': 0.05,          # delta, the hysteresis on switching regions
        'replan_probability': 0.25,   # chance per step of reconsidering the goal region
        'keep': 0.5,             # distance kept from the targets' centre of gravity, in sensing ranges
        'shared_weight': 0.25,   # weight in that centre of a target a peer also reported
        'repel_range': 2.0,      # teammate repulsion range, in sensing ranges (2 = one FOV side)
        'w_repel': 1.0,
        'turn_probability': 0.05,
        'urgency': 'surplus',    # surplus: (N_T - N_R - 1) per FOV area; ratio: N_T / (N_R + 1), targets per sensor
        'memory': 0.0,           # half-life in steps of each region's remembered target count (0: none)
        'remember': 'max',       # max: the higher of the count now and the remembered; seen: the count now where a
                                 # sensor stands, the remembered elsewhere
        'peers': 'use',          # use: decide on the peers' packets too; ignore: on its own view alone (the ablation
                                 # of the broadcast: no shared targets, sensor densities or teammate repulsion)
    }

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        fov = geometry.as_fov(info.fov)
        cells = max(1, int(round(info.area / (params['region_cell'] * fov.width))))
        self.regions = build_regions(info.area, info.obstacles, cells=cells,
                                     min_width=params['min_region'] * fov.width)
        self.urgency_scale = fov.area / self.regions.areas
        self.reach = fov.reach
        self.obstacles = geometry.as_segments(info.obstacles)
        self.obstacle_lo = np.minimum(self.obstacles[:, 0:2], self.obstacles[:, 2:4])
        self.obstacle_hi = np.maximum(self.obstacles[:, 0:2], self.obstacles[:, 2:4])
        self.clearance = 2.0 * info.sensor_speed
        self.goal = None
        self.goal_point = None
        self.heading = None
        self.last = None
        self.remembered = np.zeros(len(self.regions))
        self.decay = 0.5 ** (1.0 / params['memory']) if params['memory'] > 0 else 0.0

    def decide(self, obs):
        if self.params['peers'] == 'ignore':
            obs = dataclasses.replace(obs, peers=())
        pos = obs.position
        regions = self.regions
        here = regions.locate(pos)
        own = obs.targets
        where = regions.locate(own[:, 1:3]) if len(own) else np.zeros(0, dtype=np.intp)
        if self.goal is None:
            self.goal = here
        if self.decay:
            now = self.densities(obs)[0]
            if self.params['remember'] == 'seen':
                seen = np.zeros(len(self.regions), dtype=bool)
                seen[self.regions.locate(np.array([pos] + [m.position for m in obs.peers], dtype=float))] = True
                self.remembered = np.where(seen, now, self.remembered * self.decay)
            else:
                self.remembered = np.maximum(now, self.remembered * self.decay)
        lost = bool(len(own)) and not (where == self.goal).any()
        if lost or self.rng.random() < self.params['replan_probability'] or np.isinf(regions.hops[here, self.goal]):
            self.deploy(obs, here)
        mine = own[where == self.goal]
        if len(mine):
            command = self.follow(pos, mine, obs.peers)
        elif here != self.goal:
            waypoint = regions.portals[here, regions.next_hop[here, self.goal]]
            command = self.toward(pos, waypoint)
            self.goal_point = regions.centers[self.goal]
        else:
            command = self.wander(pos)
            self.goal_point = regions.centers[self.goal]
        if was_blocked(self.last, pos, ignore_below=0.25 * self.info.sensor_speed):
            heading = self.rng.uniform(0.0, 2.0 * np.pi)
            command = self.info.sensor_speed * np.array([np.cos(heading), np.sin(heading)])
        self.last = (pos.copy(), command)
        return command

    def message(self, obs):
        """Explicit cooperation: position, goal point and every target in view (id, x, y, vx, vy).

        With `peers: ignore` no peer reads it, and it carries no targets: the
        position and goal stay, since every agent of a distributed run waits
        for a message from each live peer before it decides.
        """
        targets = obs.targets if self.params['peers'] == 'use' else ()
        return PeerMessage(self.sensor_id, step=obs.step,
                           position=(float(obs.position[0]), float(obs.position[1])),
                           goal=(float(self.goal_point[0]), float(self.goal_point[1])),
                           targets=np.array(targets, dtype=float).reshape(-1, 5))

    def densities(self, obs):
        """(N_T, N_R) per region: distinct targets reported, other sensors in or headed for it."""
        n = len(self.regions)
        tables = [obs.targets] + [m.targets for m in obs.peers if len(m.targets)]
        if len(tables) > 1:
            known = np.concatenate(tables)
            known = known[np.unique(known[:, 0], return_index=True)[1]]
        else:
            known = obs.targets
        if len(known):
            n_targets = np.bincount(self.regions.locate(known[:, 1:3]), minlength=n)
        else:
            n_targets = np.zeros(n, dtype=np.intp)
        if not obs.peers:
            return n_targets, np.zeros(n, dtype=np.intp)
        points = np.array([m.position for m in obs.peers] + [m.goal for m in obs.peers], dtype=float)
        where = self.regions.locate(points).reshape(2, -1)
        n_sensors = np.bincount(where[0], minlength=n) + np.bincount(where[1][where[1] != where[0]], minlength=n)
        return n_targets, n_sensors

    def urgency(self, obs):
        """U(r) = area(FOV) (N_T - N_R - 1) / area(r): the surplus targets per FOV if this sensor joined r.

        With `memory`, N_T is each region's count remembered with that
        half-life when it is above the count reported now (the abstract's
        "maintains urgency estimates"); `urgency: ratio` reads the two
        densities as targets per sensor, N_T / (N_R + 1), instead.
        """
        n_targets, n_sensors = self.densities(obs)
        if self.decay:
            n_targets = self.remembered
        if self.params['urgency'] == 'ratio':
            return n_targets / (n_sensors + 1.0)
        return (n_targets - n_sensors - 1) * self.urgency_scale

    def deploy(self, obs, here):
        """Coarse deployment: switch goal to argmax U - c hops only if it beats the goal by delta."""
        value = self.urgency(obs) - self.params['hop_cost'] * self.regions.hops[here]
        best = int(np.argmax(value))
        if value[best] > value[self.goal] + self.params['margin']:
            self.goal = best

    def follow(self, pos, targets, peers):
        """Keep `keep` sensing ranges from the weighted centre of gravity, away from teammates."""
        reported = {i for m in peers for i in m.targets[:, 0].tolist()}
        shared = self.params['shared_weight']
        weights = np.array([shared if i in reported else 1.0 for i in targets[:, 0].tolist()])
        if not weights.any():                   # shared_weight 0 and every target reported: all count alike
            weights = np.ones(len(targets))
        cog = weights @ targets[:, 1:3] / weights.sum()
        self.goal_point = cog
        away = unit(pos - cog)
        command = self.toward(pos, cog + self.params['keep'] * self.reach * away)
        if peers:
            others = np.array([m.position for m in peers], dtype=float)
            vec = pos - others
            d = np.hypot(vec[:, 0], vec[:, 1])
            reach = self.params['repel_range'] * self.reach
            push = np.clip(1.0 - d / reach, 0.0, None) / np.maximum(d, 1e-12)
            command = command + self.params['w_repel'] * self.info.sensor_speed * (vec * push[:, None]).sum(axis=0)
        return self.clip(command)

    def wander(self, pos):
        """A random heading kept for a while, turned back into the goal region before leaving it."""
        speed = self.info.sensor_speed
        if self.heading is None or self.rng.random() < self.params['turn_probability']:
            self.heading = self.rng.uniform(0.0, 2.0 * np.pi)
        step = speed * np.array([np.cos(self.heading), np.sin(self.heading)])
        ahead = np.clip(pos + 4.0 * step, 0.0, self.info.area)
        if self.regions.locate(ahead) != self.goal or (ahead != pos + 4.0 * step).any():
            inward = self.regions.centers[self.goal] - pos
            self.heading = np.arctan2(inward[1], inward[0]) + self.rng.uniform(-0.5 * np.pi, 0.5 * np.pi)
            step = speed * np.array([np.cos(self.heading), np.sin(self.heading)])
        return step

    def toward(self, pos, point):
        """Straight to `point`, or round the tip of the first obstacle in the way.

        Merged regions need not be convex, so a straight move inside one can
        meet an obstacle; the detour aims just past the obstacle end that
        makes the shorter way round.
        """
        point = np.asarray(point, dtype=float)
        if self.obstacle_in_way(pos, point):
            hits = geometry.segments_cross(pos, point, self.obstacles)[0]
            if hits.any():
                blocking = self.obstacles[hits]
                seg = blocking[np.argmin(geometry.point_segment_distance(pos, blocking)[0])]
                ends = seg.reshape(2, 2)
                tips = ends + self.clearance * np.array([unit(ends[0] - ends[1]), unit(ends[1] - ends[0])])
                way = np.hypot(*(tips - pos).T) + np.hypot(*(tips - point).T)
                point = tips[np.argmin(way)]
        return self.clip(point - pos)

    def obstacle_in_way(self, pos, point):
        """Cheap pre-test: does the box around pos -> point overlap any obstacle's box?"""
        if not len(self.obstacles):
            return False
        lo, hi = np.minimum(pos, point), np.maximum(pos, point)
        return bool(((self.obstacle_lo <= hi) & (self.obstacle_hi >= lo)).all(axis=1).any())

    def clip(self, command):
        norm = float(np.hypot(command[0], command[1]))
        speed = self.info.sensor_speed
        return command * (speed / norm) if norm > speed else command
