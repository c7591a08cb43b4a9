"""The learning environment (mtd_core.env): PettingZoo's own tests, the same numbers as run_once, seeding, rendering."""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

from mtd_core.encoding import Encoding
from mtd_core.engine import run_once, target_track
from mtd_core.env import MtdEnv, drive, k1_reward
from mtd_core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
STEPS, WARMUP = 60, 40


@pytest.fixture(scope='module')
def standard():
    return load_scenario('standard')


@pytest.mark.parametrize('options', [{'case': 'unknown'}, {'case': 'known', 'flat': True, 'share': 'targets'}])
def test_the_env_passes_the_pettingzoo_api_and_seed_tests(standard, options):
    with warnings.catch_warnings():
        warnings.simplefilter('error')          # the api test warns of what it does not assert
        parallel_api_test(MtdEnv(standard, steps=30, warmup=WARMUP, **options), num_cycles=100)
        parallel_seed_test(lambda: MtdEnv(standard, steps=30, warmup=WARMUP, **options))


@pytest.mark.parametrize('algorithm', ['parker', 'sj', 'krishna'])
@pytest.mark.parametrize('case', ['known', 'unknown'])
def test_driving_the_env_with_a_bundled_algorithm_equals_run_once_step_by_step(standard, algorithm, case):
    env = MtdEnv(standard, case, steps=STEPS, warmup=WARMUP)
    counts = drive(env, algorithm, 3, run=1)
    reference = run_once(standard, case, algorithm, 3, 1, STEPS, WARMUP, keep_trails=True)
    np.testing.assert_array_equal(counts, reference.counts)
    np.testing.assert_array_equal(env.snapshot.sensors, reference.trails[-1])
    assert not np.array_equal(reference.trails[0], reference.trails[-1]), 'the sensors never moved'
    assert env.snapshot.step == WARMUP + STEPS - 1 and env.agents == []


def test_the_episode_is_the_measured_steps_and_the_reward_is_the_k1_fraction_of_each_new_state(standard):
    env = MtdEnv(standard, 'unknown', steps=STEPS, warmup=400)
    _, infos = env.reset(seed=5)
    calls, rewards = 0, []
    assert infos['sensor_0']['step'] == 400
    while env.agents:
        _, reward, terminations, truncations, infos = env.step({a: np.array([3.0, -1.0]) for a in env.agents})
        calls += 1
        counts = infos['sensor_2']['counts']
        assert set(reward.values()) == {k1_reward(counts)}
        rewards.append(reward['sensor_0'])
        assert not any(terminations.values()) and all(truncations.values()) == (calls == STEPS - 1)
    assert calls == STEPS - 1 and len(set(rewards)) > 1
    assert MtdEnv(standard, 'unknown', reward='seen').reward_of(np.array([1, 2, 1, 0, 0, 0])) == 0.75
    with pytest.raises(RuntimeError, match='call reset'):
        env.step({})


def test_reset_with_a_seed_gives_the_targets_of_mtd_sim_and_reset_without_one_the_next_run(standard):
    env = MtdEnv(standard, 'known', steps=STEPS, warmup=WARMUP)
    env.reset(seed=9)
    np.testing.assert_array_equal(env.snapshot.targets, target_track(standard, 'known', 9, 0, 2, WARMUP).targets(0))
    env.reset()
    np.testing.assert_array_equal(env.snapshot.targets, target_track(standard, 'known', 9, 1, 2, WARMUP).targets(0))
    env.reset(seed=9, options={'run': 4})
    np.testing.assert_array_equal(env.snapshot.targets, target_track(standard, 'known', 9, 4, 2, WARMUP).targets(0))
    assert len(env.snapshot.targets)


def test_the_flat_observation_is_gymnasium_flatten_of_the_dict_and_holds_only_the_observation(standard):
    env = MtdEnv(standard, 'unknown', steps=STEPS, warmup=WARMUP, share='targets')
    flat = MtdEnv(standard, 'unknown', steps=STEPS, warmup=WARMUP, share='targets', flat=True)
    obs, _ = env.reset(seed=2)
    flat_obs, _ = flat.reset(seed=2)
    for _ in range(20):
        actions = {a: np.array([2.0, 2.0]) for a in env.agents}
        obs, *_ = env.step(actions)
        flat_obs, *_ = flat.step(actions)
    space = env.observation_space('sensor_1')
    assert flat.observation_space('sensor_1').shape == (spaces.flatdim(space),) == (env.encoding.size,)
    assert env.encoding.size == Encoding.flat_size(standard.n_sensors, 8, 'targets')
    for agent, o, seen in zip(env.possible_agents, obs.values(), env.observations):
        single = env.encoding.encode(seen)        # what the policy algorithm computes from its own Observation
        assert list(single) == list(o) and all(np.array_equal(single[k], o[k]) for k in o)
        assert space.contains(o)
        np.testing.assert_array_equal(flat_obs[agent], spaces.flatten(space, o))
        np.testing.assert_array_equal(env.encoding.unflatten(flat_obs[agent])['targets'], o['targets'])
    i = 3
    seen = env.observations[i]
    o = obs[f'sensor_{i}']
    assert o['n_targets'][0] == len(seen.targets) and o['target_mask'].sum() == min(len(seen.targets), 8)
    assert o['peer_mask'].sum() == standard.n_sensors - 1      # every peer's message of the step before
    np.testing.assert_array_equal(o['peers'], [m.position for m in seen.peers])
    assert not np.array_equal(o['peers'], np.delete(env.snapshot.sensors, i, axis=0))   # a step old


@pytest.mark.parametrize('share', ['position', 'targets'])
def test_the_default_messages_are_the_encodings_message_of_each_observation(standard, share):
    env = MtdEnv(standard, 'unknown', steps=STEPS, share=share)          # the scenario's warm-up: targets to share
    told = MtdEnv(standard, 'unknown', steps=STEPS, share=share)
    env.reset(seed=5)
    told.reset(seed=5)
    shared = 0
    for step in range(40):
        actions = {a: np.array([2.0, -1.0 if step % 3 else 1.0]) for a in env.agents}
        obs, *_ = env.step(actions)             # its own messages from its snapshot, its Observations never made
        assert env._observations is None
        told_obs, *_ = told.step(actions, {a: told.encoding.message(o)
                                           for a, o in zip(told.possible_agents, told.observations)})
        for a in env.possible_agents:
            assert all(np.array_equal(obs[a][k], told_obs[a][k]) for k in told_obs[a])
        assert len(env.inbox) == len(told.inbox) == standard.n_sensors
        for mine, theirs in zip(env.inbox, told.inbox):
            assert (mine.sensor_id, mine.step, mine.position) == (theirs.sensor_id, theirs.step, theirs.position)
            np.testing.assert_array_equal(mine.targets, theirs.targets)
            shared += len(mine.targets)
    assert (shared > 0) == (share == 'targets')


def test_render_draws_the_scene_as_an_rgb_array(standard):
    env = MtdEnv(standard, 'known', steps=STEPS, warmup=WARMUP, render_mode='rgb_array')
    env.reset(seed=1)
    first = env.render()
    for _ in range(10):
        env.step({a: np.array([3.0, 0.0]) for a in env.agents})
    later = env.render()
    assert first.shape == later.shape and first.shape[2] == 3 and first.dtype == np.uint8
    assert not np.array_equal(first, later)
    assert MtdEnv(standard).render() is None


def test_bad_env_arguments_are_refused(standard):
    for kwargs, text in (({'case': 'both'}, 'case must be'), ({'reward': 'k2'}, 'reward must be'),
                         ({'share': 'plan'}, 'share must be'), ({'target_slots': 0}, 'target_slots'),
                         ({'steps': 1}, 'at least 2'), ({'render_mode': 'human'}, 'render_mode')):
        with pytest.raises(ValueError, match=text):
            MtdEnv(standard, **kwargs)


def test_the_external_library_snippet_in_docs_learning_runs():
    doc = (ROOT / 'docs' / 'learning.md').read_text()
    snippet = re.search(r'<!-- tested: external -->\n```python\n(.*?)```', doc, re.S).group(1)
    scope = {}
    exec(compile(snippet, 'docs/learning.md', 'exec'), scope)
    assert scope['steps'] >= 10
