"""Compile every kernel into numba's on-disk cache: `python -m mtd_core.compile`.

`make setup` runs it once the sources are in place, so that no process of a
run (a grid worker, a sensor agent) compiles at its first step: a short run
of each bundled algorithm with kernels of its own or the world's, in both
cases, on a scenario with obstacles, after the scenario's whole warm-up (so
that targets are in view and peers near), calls each kernel with the argument
types real runs give it; a short episode of the learning env with the peers'
targets shared calls the encoding's kernels (the policy algorithm runs those
and the world's, and needs a weights file); and a short run of the mobile
ceiling (`mtd experiments --ceiling`) in both cases.
"""

import time

from . import engine, jit, mobile_ceiling
from .env import MtdEnv
from .scenario import CASES, load_scenario

ALGORITHMS = ('stationary', 'random', 'local', 'parker', 'sj', 'krishna')


def main():
    start = time.perf_counter()
    jit.load()
    scenario = load_scenario('obstacles8')
    for algorithm in ALGORITHMS:
        for case in CASES:
            engine.run_once(scenario, case, algorithm, seed=1, run=0, steps=40)
    for case in CASES:
        env = MtdEnv(scenario, case, share='targets', steps=40)
        env.reset(seed=1)
        while env.agents:
            env.step({})
        env.encoding.encode(env.observations[0])
        mobile_ceiling.run_once(scenario, case, seed=1, run=0, steps=40)
    print(f'mtd_core kernels compiled and cached in {time.perf_counter() - start:.1f} s')


if __name__ == '__main__':
    main()
