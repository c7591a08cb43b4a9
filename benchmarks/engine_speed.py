"""In-process speed: steps/s and runs/s per algorithm, Krishna's planning time against T,
and the projected time of the full experiment grid on this machine (its runs on shared TargetTracks).

    .venv/bin/python benchmarks/engine_speed.py [--runs 2] [--steps 1000]
"""

import argparse
import os
import time

import numpy as np

from mtd_core import engine
from mtd_core.algorithms import REGISTRY
from mtd_core.algorithms.base import Observation
from mtd_core.scenario import load_scenario
from mtd_core.world import targets_fingerprint

CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')


def time_runs(scenario, case, algorithm, runs, steps, warmup):
    """Seconds per run and steps/s, after a short run that builds the per-scenario caches.

    A grid worker builds them once per scenario and then does dozens of runs,
    so the set-up is left out of the figure.
    """
    engine.run_once(scenario, case, algorithm, seed=1, run=99, steps=5, warmup=0)
    start = time.perf_counter()
    for r in range(runs):
        engine.run_once(scenario, case, algorithm, seed=1, run=r, steps=steps, warmup=warmup)
    elapsed = time.perf_counter() - start
    return elapsed / runs, (steps + warmup) * runs / elapsed


def time_grid_group(scenarios, case, algorithms, steps, warmup):
    """Seconds of what the grid does for one seed and run index of scenarios that move targets alike
    (world.targets_fingerprint): one shared TargetTrack and a run of each algorithm on each scenario."""
    for scenario in scenarios:
        for algorithm in algorithms:
            engine.run_once(scenario, case, algorithm, seed=1, run=99, steps=5, warmup=0)
    start = time.perf_counter()
    track = engine.target_track(scenarios[0], case, 1, 0, steps, warmup)
    for scenario in scenarios:
        for algorithm in algorithms:
            engine.run_once(scenario, case, algorithm, 1, 0, steps, warmup, track=track)
    return time.perf_counter() - start


def krishna_planning_time(scenario, horizons, steps=150):
    """Mean decide() time of one Krishna sensor per step, against the horizon T."""
    out = []
    for horizon in horizons:
        scenario_t = scenario.__class__(**{**scenario.__dict__,
                                           'algorithms': {**scenario.algorithms, 'krishna': {'horizon': horizon}}})
        agents = engine.make_agents(scenario_t, 'krishna', 1, 0)
        world = engine.World(scenario_t, 'known', engine.world_rng(1, 0))
        spent, calls = 0.0, 0
        inbox = []
        for t in range(steps):
            snap = world.observe()
            commands, outbox = np.zeros((scenario.n_sensors, 2)), []
            for i, agent in enumerate(agents):
                obs = Observation(t, i, snap.sensors[i], snap.visible_targets(i),
                                  tuple(m for m in inbox if m.sensor_id != i))
                t0 = time.perf_counter()
                commands[i] = agent.decide(obs)
                if t >= 20:
                    spent += time.perf_counter() - t0
                    calls += 1
                msg = agent.message(obs)
                if msg is not None:
                    outbox.append(msg)
            inbox = engine.transmit(outbox)
            world.advance(commands)
        out.append((horizon, spent / calls * 1e6))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=2)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=600)
    args = parser.parse_args()
    scenario = load_scenario('standard')
    algorithms = [a for a in ('stationary', 'random', 'local', 'parker', 'sj', 'krishna') if a in REGISTRY]
    print(f'In-process engine, standard scenario, {args.runs} runs x ({args.warmup} + {args.steps}) steps, one core')
    print(f'{"algorithm":<11} {"case":<8} {"s/run":>7} {"steps/s":>9} {"runs/s":>7}')
    per_run = {}
    for algorithm in algorithms:
        for case in ('known', 'unknown'):
            seconds, rate = time_runs(scenario, case, algorithm, args.runs, args.steps, args.warmup)
            per_run[(algorithm, case)] = seconds
            print(f'{algorithm:<11} {case:<8} {seconds:7.2f} {rate:9.0f} {1 / seconds:7.3f}')
    base = per_run[('stationary', 'known')]
    print('\nratio to the stationary baseline (world stepping and metrics alone):')
    for (algorithm, case), seconds in per_run.items():
        print(f'  {algorithm:<11} {case:<8} x{seconds / base:5.2f}')

    if 'krishna' in REGISTRY:
        print('\nKrishna: mean decide() time per sensor per step against the horizon T')
        for horizon, micros in krishna_planning_time(scenario, (2, 4, 6, 8, 10)):
            print(f'  T = {horizon:<3d} {micros:8.0f} us')

    paper = [a for a in ('krishna', 'parker', 'sj') if a in REGISTRY]
    cores = os.cpu_count() or 1
    groups = {}
    for config in CONFIGS:
        scenario = load_scenario(config)
        groups.setdefault(targets_fingerprint(scenario), []).append(scenario)
    seconds = sum(time_grid_group(scenarios, case, paper, args.steps, args.warmup)
                  for scenarios in groups.values() for case in ('known', 'unknown'))
    grid = 50 * seconds / cores
    print(f'\nprojected full grid (7 configs x 2 cases x {len(paper)} algorithms x 50 runs) on {cores} cores: '
          f'{grid / 60:.1f} min (per case and group of configs that move targets alike one TargetTrack and a run '
          f'of each algorithm on each config, as the grid does, after a warming run; issue #11: at most 8 min)')
    print('time the real thing with: time .venv/bin/mtd experiments --out out/grid-timing')


if __name__ == '__main__':
    main()
