"""Train a linear sensor policy from scratch with the cross-entropy method, in numpy (docs/learning.md).

    nice -n 19 .venv/bin/python examples/learned-policy/train.py

The policy is `Policy`'s network with one layer over the hand-picked
features of `encoding.FEATURES`: the displacement is
`sensor_speed * tanh(features @ w)`. Its weights are five gains, one per
2-D feature (the offsets of the seen targets and of those only this sensor
holds, their velocity, the push from the peers, the offset from the
centre), each the same for x and y: a policy that turns and mirrors with
the scene. Every sensor runs the same gains. CEM draws a population of
gains from a Gaussian, scores each by its mean team reward (the k = 1
fraction) over training episodes of the standard scenario in both cases,
and refits the Gaussian to the best.

The training episodes use seed 1000, not the seed the table in
docs/learning.md is measured on. Everything is drawn from `--seed`, so
the same command writes the same weights.npz.
"""

import argparse
import copy
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from mtd_core.algorithms.policy import save_weights
from mtd_core.encoding import FEATURES
from mtd_core.env import MtdEnv

HERE = Path(__file__).resolve().parent
TRAIN_SEED = 1000
#: The 2-D features the gains weigh: (x feature, y feature) by name.
PAIRS = [(FEATURES.index(f'{name}_{a}'), FEATURES.index(f'{name}_{b}'))
         for name, a, b in (('target', 'dx', 'dy'), ('only_mine', 'dx', 'dy'), ('target', 'vx', 'vy'),
                            ('peer_push', 'x', 'y'), ('centre', 'dx', 'dy'))]


def layers_of(gains):
    """The one layer of `gains`: x out of the x features, y out of the y features, no bias."""
    w = np.zeros((len(FEATURES), 2))
    for gain, (x, y) in zip(gains, PAIRS):
        w[x, 0] = w[y, 1] = gain
    return [(w, np.zeros(2))]


def warmed_envs(episodes, steps):
    """One env per training episode, reset (its warm-up done) once: each candidate plays a copy."""
    envs = []
    for i in range(episodes):
        env = MtdEnv('standard', ('known', 'unknown')[i % 2], steps=steps)
        obs, _ = env.reset(seed=TRAIN_SEED, options={'run': i // 2})
        envs.append((env, obs))
    return envs


def episode_return(env, obs, gains):
    """The mean team reward of one episode with every sensor on the policy of `gains`."""
    env = copy.deepcopy(env)
    (w, b), = layers_of(gains)
    speed, total = env.scenario.sensor_speed, 0.0
    while env.agents:
        actions = {a: speed * np.tanh(env.encoding.features(obs[a]) @ w + b) for a in env.agents}
        obs, rewards, _, _, _ = env.step(actions)
        total += next(iter(rewards.values()))
    return total / (env.steps - 1)


ENVS = None


def score(gains):
    return float(np.mean([episode_return(env, obs, gains) for env, obs in ENVS]))


def init_worker(episodes, steps):
    global ENVS
    ENVS = warmed_envs(episodes, steps)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seed', type=int, default=11, help='draws the population (default %(default)s)')
    parser.add_argument('--iterations', type=int, default=6)
    parser.add_argument('--population', type=int, default=8)
    parser.add_argument('--elite', type=int, default=2)
    parser.add_argument('--episodes', type=int, default=2, help='training episodes, alternating known and unknown')
    parser.add_argument('--steps', type=int, default=600, help='measured steps of a training episode')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--out', default=str(HERE / 'weights.npz'))
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    mean, std = np.zeros(len(PAIRS)), np.full(len(PAIRS), 3.0)
    started = time.perf_counter()
    with ProcessPoolExecutor(args.jobs, initializer=init_worker, initargs=(args.episodes, args.steps)) as pool:
        for it in range(args.iterations):
            population = mean + std * rng.standard_normal((args.population, len(mean)))
            scores = np.array(list(pool.map(score, population)))
            elite = population[np.argsort(-scores, kind='stable')[:args.elite]]
            mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.1
            print(f'iteration {it + 1}: best {scores.max():.4f}, mean {scores.mean():.4f}, gains {np.round(mean, 2)}, '
                  f'{time.perf_counter() - started:.0f} s', flush=True)
        final = pool.submit(score, mean).result()
    save_weights(args.out, layers_of(mean), input='features')
    print(f'the mean of the last elite scores {final:.4f} on the training episodes; wrote {args.out} '
          f'({time.perf_counter() - started:.0f} s)')


if __name__ == '__main__':
    main()
