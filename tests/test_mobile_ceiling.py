"""The mobile ceiling (mtd_core.mobile_ceiling): a known answer, the world's motion rules, and the bundled algorithms."""

import dataclasses

import numpy as np
import pytest

from mtd_core import mobile_ceiling
from mtd_core.engine import run_once, warm_up, world_rng
from mtd_core.scenario import load_scenario
from mtd_core.world import World


def test_move_sensors_is_the_worlds_own_motion_rule():
    sc = load_scenario('obstacles8')
    rng = np.random.default_rng(3)
    start = rng.uniform(0, sc.area, (4000, 2))
    commands = rng.normal(0, 2 * sc.sensor_speed, (4000, 2))
    world = World(sc, 'known', None)
    world.sensors = start.copy()
    world._move_sensors(commands.copy())
    mine = mobile_ceiling.move_sensors(start, commands, sc.area, sc.sensor_speed, world.obstacles)
    assert (mine == world.sensors).all()
    assert (mine != start + commands).any(axis=1).sum() > 2000          # the speed limit and the slides were tried


@pytest.mark.parametrize('config, case', [('standard', 'known'), ('standard', 'unknown'), ('obstacles8', 'known')])
def test_every_planned_way_is_one_the_world_moves_a_sensor_along(config, case):
    """Each step of every way tried, commanded to the world as the planner commands it, lands where the plan says."""
    sc = load_scenario(config)
    world = World(sc, case, world_rng(1, 0))
    warm_up(world, 600)
    planner = mobile_ceiling.MobileCeiling(sc, case)
    pos, inside = planner.predict(world)
    posts = planner.posts(world)
    anchors = np.concatenate([planner.anchors(pos, inside), np.repeat(posts[:, None], planner.settings.horizon + 1, 1)])
    ways, tried = planner.rollout(world.sensors, anchors, len(posts))
    assert tried[:, 0].all() and 0.05 < tried[:, 1:].mean() < 1                # holding still, and some anchors
    assert (ways[:, 0] == world.sensors[:, None]).all()
    ways = ways[tried]
    mover = World(sc, case, None)
    moved = 0
    for u in range(planner.settings.horizon):
        mover.sensors = ways[:, u].copy()
        mover._move_sensors(ways[:, u + 1] - ways[:, u])
        assert np.abs(mover.sensors - ways[:, u + 1]).max() < 1e-9
        moved += (ways[:, u + 1] != ways[:, u]).any(axis=1).sum()
    assert moved > 0.5 * len(ways) * planner.settings.horizon                 # most ways move most steps


def test_sensors_that_reach_any_point_in_one_step_see_every_target_when_there_are_fewer_targets_than_sensors():
    """One source, few targets, sensors faster than the area's diagonal; from the first move on nothing is unseen."""
    base = load_scenario('no_obstacles')
    sc = dataclasses.replace(base, sources=('top',), emission_rate=0.01, sensor_speed=1.5 * base.area,
                             warmup=300, steps=500)
    for run in (0, 1):
        result = mobile_ceiling.run_once(sc, 'known', seed=1, run=run)
        present = result.counts.sum(axis=1)
        assert present.max() < sc.n_sensors and present.sum() > 600    # fewer targets than sensors, but targets
        assert result.counts[1:, 0].sum() == 0                         # after the first move, every target seen
        assert result.counts[0, 0] > 0                                 # the start layout alone does not see them


ALGORITHMS = ('krishna', 'parker', 'sj', 'random', 'stationary', 'local')


@pytest.mark.parametrize('case', ['known', 'unknown'])
def test_the_mobile_ceiling_sees_at_least_as_much_as_every_bundled_algorithm_in_the_standard_case(case):
    """The mean seen fraction (1 - k0) over the same 2 runs of 300 measured steps: the same targets for all."""
    sc = load_scenario('standard')
    runs, steps = 2, 300
    mobile = np.mean([1 - mobile_ceiling.run_once(sc, case, 1, r, steps).summary().fractions[0] for r in range(runs)])
    for algorithm in ALGORITHMS:
        seen = np.mean([1 - run_once(sc, case, algorithm, 1, r, steps).summary().fractions[0] for r in range(runs)])
        assert mobile >= seen, (algorithm, mobile, seen)


def test_the_mobile_ceiling_is_deterministic():
    sc = load_scenario('standard')
    one = mobile_ceiling.run_once(sc, 'unknown', 1, 0, 60)
    two = mobile_ceiling.run_once(sc, 'unknown', 1, 0, 60)
    assert (one.counts == two.counts).all()


def test_mtd_ceiling_mobile_prints_its_rows_and_refuses_a_bad_seed():
    import json
    import subprocess
    import sys
    cmd = [sys.executable, '-m', 'mtd_bringup.cli', 'ceiling', '--mobile', '--scenario', 'no_obstacles',
           '--cases', 'known', '--runs', '2', '--steps', '40']
    proc = subprocess.run([*cmd, '--json'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(proc.stdout)['rows']
    direct = mobile_ceiling.run_many(load_scenario('no_obstacles'), 'known', 1, 2, 40)[0]
    assert row['algorithm'] == 'mobile_ceiling' and row['runs'] == 2 and abs(row['seen'] - (1 - direct.k[0])) < 1e-12
    text = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert text.returncode == 0 and 'mobile ceiling of 5 sensors' in text.stdout, text.stderr
    bad = subprocess.run([*cmd, '--seed', '-1'], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.startswith('mtd ceiling: error: ') and 'Traceback' not in bad.stderr
