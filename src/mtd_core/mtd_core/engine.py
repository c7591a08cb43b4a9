"""The in-process engine: world and agents in one loop, the reference for every other runner.

Each step: the world reports its state, every agent decides from its own
observation plus the peer messages of the step before, the world advances.
The distributed system runs the same sequence over DDS (the engine leaves
out the advance after the last measured step: nothing looks at its state).
"""

import dataclasses

import numpy as np

from . import metrics
from .algorithms import WorldInfo, algorithm_params, make_algorithm
from .algorithms.base import Observation
from .packets import PeerMessage, wire_size
from .scenario import check_algorithm
from .world import ReplayWorld, World, targets_fingerprint


def world_rng(seed, run):
    return np.random.default_rng([seed, run, 0])


def agent_rng(seed, run, sensor_id):
    return np.random.default_rng([seed, run, 1, sensor_id])


@dataclasses.dataclass
class RunResult:
    counts: np.ndarray           # (steps, S + 1) measured detection counts
    peer_bytes: np.ndarray       # (steps,) CDR bytes of peer messages sent per measured step
    trails: np.ndarray | None    # (steps, S, 2) sensor positions, when asked for
    last: object = None          # the final Snapshot (for plots)

    def summary(self):
        return metrics.summarize_run(self.counts)


def make_agents(scenario, algorithm, seed, run):
    info = WorldInfo.from_scenario(scenario)
    params = algorithm_params(scenario, algorithm)
    return [make_algorithm(algorithm, i, info, params, agent_rng(seed, run, i))
            for i in range(scenario.n_sensors)]


#: Steps between two calls of a run's `progress(phase, done, total)`: often enough for a heartbeat, nothing beside a step.
PROGRESS_EVERY = 10


def warm_up(world, steps, progress=None):
    """Fill the area with targets: the world runs with the sensors held at their start positions.

    The algorithms are not called; measuring and deciding start together
    at step `steps`, from the scenario's start layout.
    """
    hold = np.zeros((world.scenario.n_sensors, 2))
    for done in range(steps):
        if progress is not None and done % PROGRESS_EVERY == 0:
            progress('warm-up step', done, steps)
        world.advance(hold)


@dataclasses.dataclass(frozen=True)
class TargetTrack:
    """The targets of every measured step of one run (scenario, case, seed, run, warm-up, steps).

    No sensor moves a target, so every algorithm's run of the same seed and
    run index sees these same targets: a grid computes them once for all its
    algorithms (`mtd experiments`). One (sum of N, 5) table and each step's
    first row, which pickles as two arrays however many steps it holds.
    """

    scenario: str              # world.targets_fingerprint of the scenario it was computed for
    case: str
    seed: int
    run: int
    first: int                 # the step index of the first table (the warm-up)
    rows: np.ndarray           # (sum over steps of N, 5) the target tables, one after the other
    starts: np.ndarray         # (steps + 1,) table i is rows[starts[i]:starts[i + 1]]

    @property
    def steps(self):
        return len(self.starts) - 1

    def targets(self, i):
        if not 0 <= i < self.steps:
            raise IndexError(f'step {self.first + i} is not in this track (steps {self.first} .. '
                             f'{self.first + self.steps - 1})')
        return self.rows[self.starts[i]:self.starts[i + 1]].copy()


def target_track(scenario, case, seed, run=0, steps=None, warmup=None, max_bytes=None):
    """The TargetTrack of a run: its warm-up and the targets of its `steps` measured steps.

    None once the tables would take more than `max_bytes`: then each run
    steps its own targets, which keeps only the current step's.
    """
    steps = scenario.steps if steps is None else steps
    warmup = scenario.warmup if warmup is None else warmup
    world = World(scenario, case, world_rng(seed, run))
    warm_up(world, warmup)
    tables, held = [], 0
    for _ in range(steps):
        tables.append(world.targets.copy())
        held += tables[-1].nbytes
        if max_bytes is not None and held > max_bytes:
            return None
        world.advance_targets()
    starts = np.cumsum([0] + [len(t) for t in tables])
    rows = np.concatenate(tables) if tables else np.zeros((0, 5))
    return TargetTrack(scenario=targets_fingerprint(scenario), case=case, seed=int(seed), run=int(run), first=warmup,
                       rows=rows, starts=starts)


def transmit(messages):
    """What the peers receive: each message as the wire carries it (float64 numbers, int32 ids).

    The round trip through the rows is exact (tests check it against
    `decode_rows(encode_rows(m))` and the distributed system), so the engine
    only normalises the types instead of encoding every message.
    """
    return [PeerMessage(sensor_id=int(m.sensor_id), step=int(m.step),
                        position=(float(m.position[0]), float(m.position[1])),
                        goal=(float(m.goal[0]), float(m.goal[1])),
                        targets=np.array(m.targets, dtype=float).reshape(-1, 5),
                        plan=np.array(m.plan, dtype=float).reshape(-1, 2)) for m in messages]


def observation(snap, sensor_id, inbox):
    """What sensor `sensor_id` knows at `snap`: its position, the targets it sees, its peers' messages in `inbox`."""
    return Observation(step=snap.step, sensor_id=sensor_id, position=snap.sensors[sensor_id],
                       targets=snap.visible_targets(sensor_id),
                       peers=tuple(msg for msg in inbox if msg.sensor_id != sensor_id))


def run_once(scenario, case, algorithm, seed, run=0, steps=None, warmup=None,
             keep_trails=False, on_step=None, track=None, progress=None):
    """One run; `on_step(snapshot, commands, messages)` sees every measured step.

    `track`: this run's targets from `target_track` (of the same scenario),
    which gives the same run without stepping the targets again.
    `progress(phase, done, total)`: called every PROGRESS_EVERY steps of the
    warm-up and of the measured steps, so a long run can say how far it is.
    """
    check_algorithm(scenario, algorithm)
    steps = scenario.steps if steps is None else steps
    warmup = scenario.warmup if warmup is None else warmup
    if track is None:
        world = World(scenario, case, world_rng(seed, run))
        warm_up(world, warmup, progress)
    else:
        mine = (targets_fingerprint(scenario), case, int(seed), int(run), warmup, steps)
        theirs = (track.scenario, track.case, track.seed, track.run, track.first, track.steps)
        if mine != theirs:
            raise ValueError(f'the track is of (scenario, case, seed, run, warm-up, steps) {theirs}, not {mine}')
        world = ReplayWorld(scenario, track)
    agents = make_agents(scenario, algorithm, seed, run)
    n = scenario.n_sensors
    counts = np.zeros((steps, n + 1), dtype=np.int64)
    peer_bytes = np.zeros(steps, dtype=np.int64)
    trails = np.zeros((steps, n, 2)) if keep_trails else None
    inbox = []
    snap = None
    for m in range(steps):
        if progress is not None and m % PROGRESS_EVERY == 0:
            progress('step', m, steps)
        snap = world.observe()
        commands = np.zeros((n, 2))
        outbox = []
        for i, agent in enumerate(agents):
            obs = observation(snap, i, inbox)
            commands[i] = agent.decide(obs)
            msg = agent.message(obs)
            if msg is not None:
                outbox.append(msg)
        if on_step is not None:
            on_step(snap, commands, outbox)
        counts[m] = snap.detection_counts()
        peer_bytes[m] = sum(wire_size(msg) for msg in outbox)
        if keep_trails:
            trails[m] = snap.sensors
        inbox = transmit(outbox)
        if m + 1 < steps:                 # what comes after the last measured step is never looked at
            world.advance(commands)
    return RunResult(counts=counts, peer_bytes=peer_bytes, trails=trails, last=snap)


def run_many(scenario, case, algorithm, seed, runs, steps=None, warmup=None, progress=None):
    """`runs` independent runs (run indices 0 .. runs - 1) and their aggregate."""
    summaries = []
    for r in range(runs):
        summaries.append(run_once(scenario, case, algorithm, seed, r, steps, warmup).summary())
        if progress is not None:
            progress(r + 1, runs)
    return metrics.aggregate(summaries), summaries
