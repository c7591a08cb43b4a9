"""The mobile ceiling: a centrally planned, all-knowing reference for sensors that move.

Not an algorithm: it is not split into sensors and sends no messages. Every
step it reads the world itself (every target's position and velocity, and
in the unknown case the wall each target drifts from) and commands all the
sensors together; the world then moves them by its own rules (speed limit,
clamping, sliding on obstacles: `World._move_sensors`). What it sees is
counted as every run is. It is a reference for what mobile sensors could
see, as `ceiling.py` is for sensors parked in the best places; it is not a
bound (it does not know the future emissions or the unknown case's random
headings), but the grid checks it against every bundled algorithm.

The plan, every `replan_every` steps, over a horizon of `horizon` steps:

Prediction. Known case: each target's straight flight with its bounces,
`geometry.bounce_step` step by step as the world moves it, so its path is
exact while it stays in the area. Unknown case: the mean of the world's
random step, `target_speed * 2 / pi` along its wall's inward normal (the
heading is uniform on [0, pi] from the wall's tangent). A target is counted
at a future step only while its predicted point is in the area, and each
counts 1 / (targets predicted in the area), as the paper's per-step
fraction weighs it.

Candidates. For each target, anchors that ride along its predicted path at
an offset from it (none, and +-`offset` sensing ranges along each axis), so
that one FOV can hold it and its neighbours; and holding still. A sensor
goes to an anchor by interception: straight at full speed to the first
point of the anchor's path it can reach in time, then along the path (the
known case's straight flights are met head on, not chased).

Rollout. Every sensor's way to every candidate is stepped with the world's
motion rules (`move_sensors`, equal to `World._move_sensors`), and the
targets each way sees (line of sight, `geometry.visible`) are counted at
steps 1, 2, 4, ... up to `sample_every` and every `sample_every` steps
after, each count weighed by the steps it stands for (a target about to
leave counts too).

Replanning. Every `replan_every` steps (8 known, 16 unknown), and in the
known case at once when a new target is in the area; in between each
sensor follows its planned way.

Assignment. Greedy: the sensor and candidate with the most predicted
single-covered weight first, then the next on what the ones before leave,
then `passes` rounds in which each sensor re-picks its best against the
others' choices (coordinate ascent; neither step ever lowers the plan's
value).

Deterministic: no random numbers of its own, ties go to holding still and
then to the first candidate.
"""

import dataclasses

import numpy as np

from . import geometry, geometry_kernels, metrics, mobile_ceiling_kernels
from .engine import RunResult, warm_up, world_rng
from .world import World


@dataclasses.dataclass(frozen=True)
class Settings:
    horizon: int = 80           # steps planned ahead
    sample_every: int = 8       # steps between the counted points of a way (after the first few)
    replan_every: int = 8       # steps between plans; in between each sensor follows its way
    offset: float = 0.5         # anchor offsets from a target, in sensing ranges
    passes: int = 2             # rounds of re-picking after the greedy assignment
    replan_on_emission: bool = True   # plan again at once when a new target is in the area
    within: float = 0.5         # a target's anchors are tried by the sensors that meet it within this much of the horizon
    angles: int = 4             # known case: emission headings standing for the targets still to come
    emission_group: int = 16    # steps of emissions one expected target stands for


#: The unknown case's targets drift at 1.3 per step and new ones stay near their wall: planning every 16 steps
#: without the emission trigger saw as much (standard, 2 runs x 600 steps: 0.656 against 0.650) for 0.44 of the time.
UNKNOWN = Settings(replan_every=16, replan_on_emission=False)


def settings_for(case):
    """The default Settings of a case."""
    return UNKNOWN if case == 'unknown' else Settings()


def move_sensors(start, commands, area, vmax, obstacles):
    """`World._move_sensors` for many rows at once: clamp to the speed, the area, slide along an obstacle or stay.

    The slide's length is rounded as numpy sums the two products (`geometry_kernels.move_sensor`, `fused` off).
    """
    return geometry_kernels.move_sensors(np.ascontiguousarray(start, dtype=float),
                                         np.ascontiguousarray(commands, dtype=float), float(area), float(vmax),
                                         geometry.as_segments(obstacles), False)


class MobileCeiling:
    """The central planner of one run; `commands(world)` gives every sensor's move for this step."""

    def __init__(self, scenario, case, settings=None):
        self.scenario = scenario
        self.case = case
        self.settings = settings = settings_for(case) if settings is None else settings
        self.obstacles = geometry.as_segments(scenario.obstacles)
        self.fov = scenario.fov
        reach = self.fov.reach * settings.offset
        grid = np.array([-reach, 0.0, reach])
        self.offsets = np.array([(dx, dy) for dx in grid for dy in grid])
        # Steps 1, 2, 4, ... up to `sample_every`, then every `sample_every` steps; each weighs the steps it stands for.
        e = settings.sample_every
        first = 2 ** np.arange(int(np.ceil(np.log2(e))))
        self.samples = np.concatenate([first[first < e], np.arange(e, settings.horizon + 1, e)])
        self.span = np.diff(self.samples, prepend=0).astype(float)
        self.plan = None            # (S, horizon + 1, 2) the planned ways
        self.age = 0                # steps since the plan was made
        self.newest = -1            # the highest target id the plan knew
        self.expected_known = None

    def commands(self, world):
        """Follow the plan; plan again every `replan_every` steps, and at once when a target has been emitted."""
        newest = int(world.targets[:, 0].max()) if len(world.targets) else -1
        emitted = self.settings.replan_on_emission and newest > self.newest
        if self.plan is None or self.age >= self.settings.replan_every or emitted:
            self.plan = self.make_plan(world)
            self.age = 0
            self.newest = max(newest, self.newest)
        self.age += 1
        return self.plan[:, self.age] - world.sensors

    def predict(self, world):
        """(positions (H + 1, N, 2), in the area (H + 1, N)) of the targets over the horizon."""
        h = self.settings.horizon
        t = world.targets
        pos = np.zeros((h + 1, len(t), 2))
        pos[0] = t[:, 1:3]
        if self.case == 'known':
            vel = t[:, 3:5].copy()
            for u in range(1, h + 1):
                pos[u] = geometry.bounce_step(pos[u - 1].copy(), vel, self.obstacles)
        else:
            drift = self.scenario.target_speed * 2.0 / np.pi * world.normal[world.target_wall]
            pos[1:] = pos[0] + np.arange(1, h + 1)[:, None, None] * drift[None]
        area = self.scenario.area
        if self.case == 'unknown' and self.scenario.unknown_target_wall == 'stay':
            np.clip(pos, 0.0, area, out=pos)                 # confined: a target at a wall stays there
        inside = ((pos >= 0.0) & (pos <= area)).all(axis=2)
        inside = np.minimum.accumulate(inside, axis=0)          # a target that left is gone
        return pos, inside

    def expected(self, world):
        """(positions (U, V, 2), weights (U, V)) at the counted steps: the targets the sources will emit.

        Every `emission_group` steps of each source stand as `angles` targets
        (known case: the headings' midpoints, each flown with its bounces;
        unknown case: one target drifting from where the source is now), each
        weighing the expected number it stands for, lambda x group / angles.
        The known case's sources stand still: its expected targets are the
        same at every plan.
        """
        if self.case == 'known' and self.expected_known is not None:
            return self.expected_known
        s = self.settings
        sc = self.scenario
        h = s.horizon
        known = self.case == 'known'
        m = s.angles if known else 1
        theta = (np.arange(m) + 0.5) * np.pi / m
        k = len(world.source_pos)
        if known:
            vel = sc.target_speed * (np.cos(theta)[None, :, None] * world.tangent[:, None]
                                     + np.sin(theta)[None, :, None] * world.normal[:, None]).reshape(-1, 2)
        else:
            vel = sc.target_speed * 2.0 / np.pi * world.normal
        path = np.zeros((h + 1, k * m, 2))
        path[0] = np.repeat(world.source_pos, m, axis=0)
        for age in range(1, h + 1):
            path[age] = geometry.bounce_step(path[age - 1].copy(), vel, self.obstacles) if known else path[age - 1] + vel
        inside = np.minimum.accumulate(((path >= 0.0) & (path <= sc.area)).all(axis=2), axis=0)
        g = s.emission_group
        emitted = np.arange(g // 2, h, g)                        # (G,) when each group stands emitted
        age = self.samples[:, None] - emitted[None]             # (U, G)
        ok = age > 0
        age = np.clip(age, 0, h)
        pos = path[age].reshape(len(self.samples), -1, 2)       # (U, G * K * M, 2)
        weight = (ok[:, :, None] & inside[age]).reshape(len(self.samples), -1) * (sc.emission_rate * g / m)
        if known:
            self.expected_known = (pos, weight)
        return pos, weight

    def posts(self, world):
        """(P, 2) fixed points in front of each source, where the targets to come pass first."""
        reach = self.fov.reach
        out = [world.source_pos[i] + world.normal[i] * reach * d + world.tangent[i] * reach * t
               for i in range(len(world.source_pos)) for d in (0.6, 1.0) for t in (-0.5, 0.0, 0.5)]
        return np.clip(np.array(out).reshape(-1, 2), 0.0, self.scenario.area)

    def anchors(self, pos, inside):
        """(C, H + 1, 2) anchor paths: hold still (one per sensor, first), then every target x offset."""
        area = self.scenario.area
        n = pos.shape[1]
        if n:
            last = np.maximum(inside.sum(axis=0) - 1, 0)         # a gone target's anchor stays where it left
            steps = np.minimum(np.arange(pos.shape[0])[:, None], last[None, :])
            ride = pos[steps, np.arange(n)[None, :]]              # (H + 1, N, 2)
            ride = ride[:, :, None, :] + self.offsets[None, None]  # (H + 1, N, K, 2)
            ride = np.clip(ride, 0.0, area).reshape(pos.shape[0], -1, 2).transpose(1, 0, 2)
        else:
            ride = np.zeros((0, pos.shape[0], 2))
        return ride

    def rollout(self, starts, anchors, posts):
        """(ways (S, C + 1, H + 1, 2), tried (S, C + 1)): every sensor's way to holding still and to each anchor.

        Candidate 0 is holding still; the last `posts` anchors are always
        tried, a target's anchor only when the sensor meets it within
        `within` of the horizon (or it is the sensor's nearest), the others
        keep the holding way and count nothing. A way is computed in closed
        form (straight at full speed to the interception point, then along
        the anchor's path); a way whose straight part meets an obstacle is
        stepped again with `move_sensors`, exactly as the world moves it, and
        one whose anchor's path then meets an obstacle or outruns the sensor
        holds still from that step on: every way is one the world moves the
        sensor along.
        """
        sc = self.scenario
        h = self.settings.horizon
        vmax = sc.sensor_speed
        n_s, n_c = len(starts), len(anchors)
        u = np.arange(h + 1)
        within = int(self.settings.within * h)
        # An anchor (never faster than a target) farther than this now cannot be met within `within` steps.
        first_gap = np.hypot(*(anchors[None, :, 0] - starts[:, None]).transpose(2, 0, 1))      # (S, C)
        nearest = np.zeros((n_s, n_c), dtype=bool)          # each sensor's nearest target anchor is always tried
        if n_c > posts:
            nearest[np.arange(n_s), np.argmin(first_gap[:, :n_c - posts], axis=1)] = True
        nearest[:, n_c - posts:] = True                      # and so are the posts
        s_idx, c_idx = np.nonzero(nearest | (first_gap <= (vmax + sc.target_speed) * within + 1e-9))
        x0 = starts[s_idx]
        # Interception: the first step k at which the anchor's path is within reach (none: head for its end).
        gap = anchors[c_idx, 1:] - x0[:, None]                                      # (P, H, 2)
        reach = np.hypot(gap[..., 0], gap[..., 1]) <= vmax * u[1:] + 1e-9
        met_r = reach.any(axis=1)
        tau_r = np.where(met_r, reach.argmax(axis=1) + 1, h)
        keep = (tau_r <= within) | nearest[s_idx, c_idx]
        s_idx, c_idx, x0, met_r, tau_r = s_idx[keep], c_idx[keep], x0[keep], met_r[keep], tau_r[keep]
        tried = np.zeros((n_s, n_c), dtype=bool)
        tried[s_idx, c_idx] = True
        aim = anchors[c_idx, tau_r]
        gap = aim - x0
        length = np.hypot(gap[:, 0], gap[:, 1])
        heading = gap / np.maximum(length, 1e-300)[:, None]
        ways = x0[:, None] + heading[:, None] * np.minimum(vmax * u[None], length[:, None])[..., None]
        riding = met_r[:, None] & (u[None] >= tau_r[:, None])
        ways[riding] = anchors[c_idx][riding]
        # A way leaves its closed form if its straight part, or a step of its anchor's path it rides, meets an
        # obstacle, or if that step is longer than the sensor's: the anchor steps are shared by all the sensors.
        used = np.unique(c_idx)
        step = np.diff(anchors[used], axis=1)
        bad = np.zeros((n_c, h), dtype=bool)
        bad[used] = np.hypot(step[..., 0], step[..., 1]) > vmax * (1 + 1e-9)
        straight_end = ways[np.arange(len(ways)), tau_r]
        redo = np.zeros(len(ways), dtype=bool)
        first = np.zeros(len(ways), dtype=int)
        if len(self.obstacles):
            bad[used] |= geometry.segments_cross(anchors[used, :-1].reshape(-1, 2), anchors[used, 1:].reshape(-1, 2),
                                                 self.obstacles).any(axis=1).reshape(len(used), h)
            hits = geometry.segments_cross(x0, straight_end, self.obstacles)
            redo = hits.any(axis=1)
            first[redo] = self.first_crossing_step(x0[redo], straight_end[redo], hits[redo])
        # The first bad anchor step from each step on (h: none); a way that rides is exact until that step.
        first_bad = np.full((n_c, h + 1), h)
        for k in range(h - 1, -1, -1):
            first_bad[:, k] = np.where(bad[:, k], k, first_bad[:, k + 1])
        # A way whose straight part meets an obstacle is stepped (it slides along it, as the world moves it);
        # one that rides its anchor into an obstacle, or faster than it can go, holds still from that step on.
        stop = np.where(met_r & ~redo, first_bad[c_idx, tau_r], h)
        for row in np.nonzero(stop < h)[0]:
            ways[row, stop[row] + 1:] = ways[row, stop[row]]
        rows = np.nonzero(redo)[0]
        if len(rows):
            ways[rows] = self.step_ways(ways[rows], anchors[c_idx[rows]], tau_r[rows], aim[rows], first[rows])
        out = np.repeat(starts[:, None, None], n_c + 1, axis=1).repeat(h + 1, axis=2)
        out[s_idx, c_idx + 1] = ways
        tried_out = np.concatenate([np.ones((n_s, 1), dtype=bool), tried], axis=1)
        return out, tried_out

    def first_crossing_step(self, p, q, hits):
        """The step of a straight way p -> q at full speed before which it meets none of the obstacles it `hits`.

        From the line intersection with each obstacle it meets, one step
        early (a touch, or a segment along the way, is then still ahead).
        """
        seg = self.obstacles
        d = q - p
        e = seg[None, :, 2:4] - seg[None, :, 0:2]
        w = seg[None, :, 0:2] - p[:, None]
        denom = d[:, None, 0] * e[..., 1] - d[:, None, 1] * e[..., 0]
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / np.where(denom == 0, np.inf, denom)
        t = np.where(hits & (denom != 0), np.clip(t, 0.0, 1.0), np.where(hits, 0.0, np.inf)).min(axis=1)
        length = np.hypot(d[:, 0], d[:, 1])
        return np.maximum(np.floor(t * length / self.scenario.sensor_speed).astype(int) - 1, 0)

    def step_ways(self, ways, a, tau, aim, start):
        """`ways` stepped again one step at a time through `move_sensors` from step `start` of each on.

        Before its `start` a way is its closed form, which is exact there; the
        rollout sends the ways that meet an obstacle or outrun the sensor. Each
        step heads for `aim` before the way's interception step `tau`, then for
        its anchor path's next point (the kernel `mobile_ceiling_kernels.step_ways`).
        """
        sc = self.scenario
        ways = np.ascontiguousarray(ways, dtype=float).copy()
        mobile_ceiling_kernels.step_ways(ways, np.ascontiguousarray(a, dtype=float), tau.astype(np.int64),
                                         np.ascontiguousarray(aim, dtype=float), start.astype(np.int64),
                                         float(sc.area), float(sc.sensor_speed), self.obstacles)
        return ways

    def make_plan(self, world):
        s = self.settings
        sensors = world.sensors.copy()
        pos, inside = self.predict(world)
        posts = self.posts(world)
        anchors = np.concatenate([self.anchors(pos, inside), np.repeat(posts[:, None], s.horizon + 1, axis=1)])
        ways, tried = self.rollout(sensors, anchors, len(posts))        # (S, C + 1, H + 1, 2), (S, C + 1)
        n_s, n_c = tried.shape
        vpos, vweight = self.expected(world)
        points = np.concatenate([pos[self.samples], vpos], axis=1)              # (U, N + V, 2)
        weight = np.concatenate([inside[self.samples].astype(float), vweight], axis=1)
        # seen[s, c, i, n] = 1: the way of sensor s to candidate c, tried, sees point n of sample i, of weight > 0
        # (geometry.visible; the kernel `mobile_ceiling_kernels.seen_table`).
        seen = mobile_ceiling_kernels.seen_table(ways, tried, self.samples, points, weight, self.fov.shape == 'square',
                                                 self.fov.reach, self.fov.reach ** 2, self.obstacles)
        weight = (weight / np.maximum(weight.sum(axis=1, keepdims=True), 1.0) * self.span[:, None]).ravel()
        choice = assign(seen.reshape(n_s, n_c, -1), weight, s.passes)
        return ways[np.arange(n_s), choice]


def assign(seen, weight, passes):
    """Each sensor's candidate: greedy on the weight covered at least once, then `passes` rounds of re-picking.

    seen (S, C, K) float32: 1 where sensor s's way to candidate c sees point k (of weight[k]), else 0.
    """
    n_s = seen.shape[0]
    weight = weight.astype(np.float32)
    count = np.zeros(seen.shape[2], dtype=np.int32)
    choice = np.full(n_s, -1)
    for _ in range(n_s):
        free = np.where(count == 0, weight, 0.0)
        gain = seen @ free                                       # (S, C)
        gain[choice >= 0] = -1.0
        s, c = np.unravel_index(int(np.argmax(gain)), gain.shape)
        choice[s] = c
        count += seen[s, c] != 0
    for _ in range(passes):
        for s in range(n_s):
            count -= seen[s, choice[s]] != 0
            choice[s] = int(np.argmax(seen[s] @ np.where(count == 0, weight, 0.0)))
            count += seen[s, choice[s]] != 0
    return choice


def run_once(scenario, case, seed, run=0, steps=None, warmup=None, settings=None):
    """One run of the mobile ceiling on the targets of (seed, run): the same targets every algorithm's run sees."""
    steps = scenario.steps if steps is None else steps
    warmup = scenario.warmup if warmup is None else warmup
    world = World(scenario, case, world_rng(seed, run))
    warm_up(world, warmup)
    planner = MobileCeiling(scenario, case, settings)
    n = scenario.n_sensors
    counts = np.zeros((steps, n + 1), dtype=np.int64)
    for m in range(steps):
        counts[m] = world.observe().detection_counts()
        if m + 1 < steps:
            world.advance(planner.commands(world))
    return RunResult(counts=counts, peer_bytes=np.zeros(steps, dtype=np.int64), trails=None)


def run_many(scenario, case, seed, runs, steps=None, warmup=None, settings=None):
    summaries = [run_once(scenario, case, seed, r, steps, warmup, settings).summary() for r in range(runs)]
    return metrics.aggregate(summaries), summaries
