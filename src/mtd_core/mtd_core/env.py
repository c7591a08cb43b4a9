"""The world as a PettingZoo `ParallelEnv`, for training sensor policies (docs/learning.md).

Agents `sensor_0 .. sensor_{S-1}` act together each step. An agent's
observation is its `Observation` encoded by `encoding.Encoding` (a Gymnasium
`Dict`, or a flat `Box` with `flat=True`); its action is the displacement
(dx, dy), which the world cuts to `sensor_speed` as it cuts every command.

An episode is one run of `mtd sim`: `reset` runs the warm-up (sensors held,
as `engine.warm_up`) and returns the first measured state; each `step`
moves the sensors and returns the next; the step that returns the last of
the scenario's `steps` measured states truncates the episode. So it takes
`steps - 1` calls, and every measured state's counts (`infos[a]['counts']`)
are those `engine.run_once` gives, step by step (`drive` checks it).

`reset(seed=s)` starts run 0 of seed s, `options={'run': r}` run r, and a
`reset()` without a seed the next run of the last seed: the targets of
`mtd sim --seed s --runs N`, in order.
"""

import functools

import numpy as np
from gymnasium import spaces
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from pettingzoo import ParallelEnv

from .algorithms.base import WorldInfo
from .encoding import Encoding
from .engine import make_agents, observation, transmit, warm_up, world_rng
from .scenario import CASES, check_algorithm, load_scenario
from .scene import draw_scene
from .world import World


def k1_reward(counts):
    """The team reward: the fraction of the targets in the area seen by exactly one sensor (the paper's k = 1).

    In Python ints (a tenth of numpy's time on six counts): the quotient
    is the same float, both divisions being IEEE's of the exact counts.
    """
    counts = counts.tolist()
    total = sum(counts)
    return counts[1] / total if total else 0.0


def seen_reward(counts):
    """The fraction of the targets in the area that at least one sensor sees (Parker's A over the targets present)."""
    counts = counts.tolist()
    total = sum(counts)
    return 1.0 - counts[0] / total if total else 0.0


REWARDS = {'k1': k1_reward, 'seen': seen_reward}
#: The action of an agent left out of `step`'s actions.
STAY = (0.0, 0.0)


class MtdEnv(ParallelEnv):
    """One scenario and case as a ParallelEnv; `reward` is a name of REWARDS or a function of a state's counts.

    `steps` and `warmup` override the scenario's, as `mtd sim --steps
    --warmup` do; `seed` is the seed of the first `reset()` without one.
    """

    metadata = {'name': 'mtd_v0', 'render_modes': ['rgb_array'], 'is_parallelizable': True}

    def __init__(self, scenario='standard', case='known', reward='k1', target_slots=8, share='position',
                 flat=False, steps=None, warmup=None, seed=1, render_mode=None):
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        if case not in CASES:
            raise ValueError(f'case must be one of {", ".join(CASES)}, got {case!r}')
        if not callable(reward) and reward not in REWARDS:
            raise ValueError(f'reward must be one of {", ".join(REWARDS)} or a function of the counts, got {reward!r}')
        if render_mode not in (None, 'rgb_array'):
            raise ValueError(f'render_mode must be None or rgb_array, got {render_mode!r}')
        self.case, self.flat, self.render_mode = case, flat, render_mode
        self.reward_of = REWARDS[reward] if isinstance(reward, str) else reward
        self.steps = self.scenario.steps if steps is None else int(steps)
        self.warmup = self.scenario.warmup if warmup is None else int(warmup)
        if self.steps < 2:
            raise ValueError(f'an episode needs at least 2 measured steps, got {self.steps}')
        self.info = WorldInfo.from_scenario(self.scenario)
        self.encoding = Encoding(self.info, target_slots, share)
        self.possible_agents = [f'sensor_{i}' for i in range(self.scenario.n_sensors)]
        self.agents = []
        self._observations = None
        self.seed, self.run = int(seed), -1
        box = functools.partial(spaces.Box, dtype=np.float64)
        self._observation_space = box(*(np.concatenate([b.ravel() for b in bounds])
                                        for bounds in zip(*self.encoding.bounds.values()))) if flat else \
            spaces.Dict({k: box(low, high) for k, (low, high) in self.encoding.bounds.items()})
        v = self.scenario.sensor_speed
        self._action_spaces = {a: box(-v, v, shape=(2,)) for a in self.possible_agents}
        self._observation_spaces = {a: self._observation_space for a in self.possible_agents}

    @property
    def observations(self):
        """The raw Observations of this state, in sensor order: what the bundled algorithms decide on.

        Made on first use in a state, so that a learner's policy, which reads
        the encodings alone, does not pay for them.
        """
        if self._observations is None:
            snap = self.snapshot
            self._observations = [observation(snap, i, self.inbox) for i in range(len(self.possible_agents))]
        return self._observations

    def observation_space(self, agent):
        return self._observation_spaces[agent]

    def action_space(self, agent):
        return self._action_spaces[agent]

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.seed, self.run = int(seed), -1
        run = (options or {}).get('run')
        self.run = self.run + 1 if run is None else int(run)
        self.world = World(self.scenario, self.case, world_rng(self.seed, self.run))
        warm_up(self.world, self.warmup)
        self.agents = list(self.possible_agents)
        self.measured = 0
        self.inbox = []
        self.trails = []
        obs, infos = self._state()
        return obs, infos

    def step(self, actions, messages=None):
        """Move every sensor by its action and return the next measured state.

        `messages` ({agent: PeerMessage or None}) are what the sensors send
        their peers this step; without it each sends what `share` says:
        its position, and with `share='targets'` the targets it sees.
        """
        if not self.agents:
            raise RuntimeError('the episode is over: call reset()')
        commands = np.array([actions.get(a, STAY) for a in self.possible_agents], dtype=float)     # World.advance checks it
        if messages is None:
            messages = dict(zip(self.possible_agents, self.encoding.messages_of(self.snapshot)))
        outbox = [m for m in map(messages.get, self.possible_agents) if m is not None]
        self.inbox = transmit(outbox)
        self.world.advance(commands)
        self.measured += 1
        obs, infos = self._state()
        reward = self.reward_of(self.counts)
        last = self.measured == self.steps - 1
        rewards = dict.fromkeys(self.agents, reward)
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, last)
        if last:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _state(self):
        """(observations, infos) of the world's current state; keeps its Observations in `observations`."""
        snap = self.world.observe()
        self.snapshot = snap
        self.counts = snap.detection_counts()
        self._observations = None
        if self.render_mode == 'rgb_array':
            self.trails.append(snap.sensors)
        obs = dict(zip(self.possible_agents, self.encoding.encode_step(snap, self.inbox, self.flat)))
        info = {'step': snap.step, 'counts': self.counts.copy()}
        return obs, dict.fromkeys(self.possible_agents, info)     # one mapping, the same for every agent

    def render(self):
        """The scene as an (H, W, 3) uint8 array: the plots' drawing of obstacles, trails, views and targets."""
        if self.render_mode != 'rgb_array':
            return None
        fig = Figure(figsize=(5, 5), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        trails = np.array(self.trails) if self.trails else self.world.sensors[None]
        draw_scene(ax, self.scenario.area, self.scenario.fov, self.scenario.obstacles, trails, self.snapshot.targets,
                   f'{self.scenario.name}, {self.case} case, step {self.snapshot.step}')
        fig.tight_layout()
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

    def close(self):
        pass


def drive(env, algorithm, seed, run=0):
    """Run a bundled algorithm's decisions and messages through `env`: the (steps, S + 1) counts of its episode.

    The same agents as `engine.run_once` (`make_agents`, their own seeds),
    deciding on the env's Observations; the counts equal run_once's.
    """
    check_algorithm(env.scenario, algorithm)
    agents = make_agents(env.scenario, algorithm, seed, run)
    _, infos = env.reset(seed=seed, options={'run': run})
    counts = [infos[env.possible_agents[0]]['counts']]
    while env.agents:
        actions, messages = {}, {}
        for name, agent, obs in zip(env.possible_agents, agents, env.observations):
            actions[name] = agent.decide(obs)
            messages[name] = agent.message(obs)
        _, _, _, _, infos = env.step(actions, messages)
        counts.append(infos[env.possible_agents[0]]['counts'])
    return np.array(counts)
