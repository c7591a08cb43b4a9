import dataclasses

import numpy as np
import pytest

from mtd_core import geometry
from mtd_core.scenario import load_scenario
from mtd_core.world import World


def _run(world, steps, commands=None):
    positions = []
    for _ in range(steps):
        before = world.targets.copy()
        sensors_before = world.sensors.copy()
        cmd = np.zeros_like(world.sensors) if commands is None else commands(world)
        world.advance(cmd)
        positions.append((before, world.targets.copy(), sensors_before, world.sensors.copy()))
    return positions


def test_emissions_follow_lambda_per_source():
    scenario = load_scenario('no_obstacles')
    world = World(scenario, 'known', np.random.default_rng(0))
    steps = 40000
    _run(world, steps)
    emitted = world.next_id
    expected = steps * scenario.emission_rate * len(scenario.sources)
    assert abs(emitted - expected) < 4 * np.sqrt(expected)


def test_emission_angles_are_uniform_into_the_area_from_the_wall():
    scenario = load_scenario('sources4')
    world = World(scenario, 'known', np.random.default_rng(1))
    angles = []
    for _ in range(20000):
        first_new = world.next_id
        world.advance(np.zeros_like(world.sensors))
        new = world.targets[world.targets[:, 0] >= first_new]
        walls = world.target_wall[world.targets[:, 0] >= first_new]
        for row, wall in zip(new, walls):
            v = row[3:5] / scenario.target_speed
            angles.append(np.arctan2(v @ world.normal[wall], v @ world.tangent[wall]))
    angles = np.array(angles)
    assert len(angles) > 1500
    assert angles.min() >= 0 and angles.max() <= np.pi
    # Uniform on [0, pi]: each quarter holds a quarter of the draws.
    quarters = np.histogram(angles, bins=4, range=(0, np.pi))[0] / len(angles)
    assert np.abs(quarters - 0.25).max() < 0.04


@pytest.mark.parametrize('case, blocked', [('known', 'stay'), ('unknown', 'stay'), ('unknown', 'follow')])
def test_neither_targets_nor_sensors_cross_an_obstacle(case, blocked):
    scenario = dataclasses.replace(load_scenario('obstacles8'), unknown_target_obstacle=blocked)
    world = World(scenario, case, np.random.default_rng(2))
    rng = np.random.default_rng(9)
    history = _run(world, 3000, commands=lambda w: rng.uniform(-5, 5, size=w.sensors.shape))
    crossings = 0
    moved = 0
    for before, after, s0, s1 in history:
        common, i0, i1 = np.intersect1d(before[:, 0], after[:, 0], return_indices=True)
        crossings += geometry.segments_cross(before[i0, 1:3], after[i1, 1:3], scenario.obstacles).any(axis=1).sum()
        crossings += geometry.segments_cross(s0, s1, scenario.obstacles).any(axis=1).sum()
        moved += len(common)
        assert (np.hypot(*(s1 - s0).T) <= scenario.sensor_speed + 1e-9).all()
        assert ((s1 >= 0) & (s1 <= scenario.area)).all()
    assert moved > 1000
    assert crossings == 0


def test_targets_leave_when_they_exit_and_known_targets_go_straight():
    scenario = load_scenario('no_obstacles')
    world = World(scenario, 'known', np.random.default_rng(4))
    for before, after, _, _ in _run(world, 2000):
        assert ((after[:, 1:3] >= 0) & (after[:, 1:3] <= scenario.area)).all()
        common, i0, i1 = np.intersect1d(before[:, 0], after[:, 0], return_indices=True)
        np.testing.assert_allclose(after[i1, 1:3], before[i0, 1:3] + before[i0, 3:5])


def test_unknown_case_sources_move_along_their_walls_and_headings_change():
    scenario = load_scenario('standard')
    world = World(scenario, 'unknown', np.random.default_rng(5))
    start = world.source_pos.copy()
    history = _run(world, 500)
    assert not np.allclose(world.source_pos, start)
    np.testing.assert_allclose(world.source_pos[0, 1], scenario.area)   # top source stays on the top wall
    np.testing.assert_allclose(world.source_pos[1, 0], 0.0)            # left source on the left wall
    before, after, _, _ = history[-1]
    common, i0, i1 = np.intersect1d(before[:, 0], after[:, 0], return_indices=True)
    assert len(common) > 3
    assert not np.allclose(before[i0, 3:5], after[i1, 3:5])


def test_detection_counts_cover_every_target_once():
    scenario = load_scenario('standard')
    world = World(scenario, 'known', np.random.default_rng(6))
    _run(world, 400)
    snap = world.observe()
    counts = snap.detection_counts()
    assert counts.sum() == len(snap.targets)
    assert len(counts) == scenario.n_sensors + 1


def _one_target_under_a_bar(blocked):
    """A top-source target just under a long horizontal obstacle: its drift (down) is blocked."""
    scenario = dataclasses.replace(load_scenario('no_obstacles'), obstacles=np.array([[200.0, 400.0, 400.0, 400.0]]),
                                   emission_rate=0.0, source_speed=0.0, unknown_target_obstacle=blocked)
    world = World(scenario, 'unknown', np.random.default_rng(3))
    world.targets = np.array([[0, 300.0, 401.0, 0.0, -2.0]])
    world.target_wall = np.array([0])
    world.target_follow = np.zeros(1)
    for _ in range(300):
        world.advance(np.zeros_like(world.sensors))
    return world.targets


def test_unknown_follow_skirts_an_obstacle_where_stay_waits_behind_it():
    stuck = _one_target_under_a_bar('stay')
    free = _one_target_under_a_bar('follow')
    assert len(stuck) == 1 and stuck[0, 2] > 400            # still above the bar after 300 steps
    assert len(free) == 0 or free[0, 2] < 400               # went round it (or already left the area)


CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')


def assert_same_run(own, replayed):
    """A run on a track is the run alone: the counts, the sensors' trails, the peer bytes and the last targets."""
    assert np.array_equal(own.counts, replayed.counts)
    assert np.array_equal(own.trails, replayed.trails) and np.array_equal(own.peer_bytes, replayed.peer_bytes)
    assert np.array_equal(own.last.targets, replayed.last.targets)


@pytest.mark.parametrize('config', CONFIGS)
@pytest.mark.parametrize('case', ['known', 'unknown'])
def test_a_run_on_its_target_track_is_the_run_that_steps_its_own_targets(config, case):
    """One track serves every algorithm of a seed and run: the sensors never move a target."""
    from mtd_core import engine
    scenario = load_scenario(config)
    track = engine.target_track(scenario, case, 7, 2, steps=60, warmup=150)
    assert track.steps == 60 and track.first == 150 and len(track.rows) > 0
    for algorithm in (['krishna', 'parker', 'sj'] if config == 'standard' else ['parker']):
        own = engine.run_once(scenario, case, algorithm, 7, 2, 60, 150, keep_trails=True)
        replayed = engine.run_once(scenario, case, algorithm, 7, 2, 60, 150, keep_trails=True, track=track)
        assert_same_run(own, replayed)


@pytest.mark.parametrize('change', [{'seed': 8}, {'run': 3}, {'case': 'unknown'}, {'steps': 59}, {'warmup': 149},
                                    {'scenario': 'sources4'}])
def test_a_track_of_another_run_is_refused(change):
    from mtd_core import engine
    track = engine.target_track(load_scenario('standard'), 'known', 7, 2, steps=60, warmup=150)
    run = {'scenario': 'standard', 'case': 'known', 'seed': 7, 'run': 2, 'steps': 60, 'warmup': 150, **change}
    with pytest.raises(ValueError, match='the track is of'):
        engine.run_once(load_scenario(run['scenario']), run['case'], 'parker', run['seed'], run['run'], run['steps'],
                        run['warmup'], track=track)


@pytest.mark.parametrize('config', ['fov75', 'fov30', 'sensors7'])
def test_scenarios_that_differ_only_in_their_sensors_share_one_track(config):
    """The grid gives one track to every config whose targets move alike (the same targets_fingerprint)."""
    from mtd_core import engine
    from mtd_core.world import targets_fingerprint
    scenario = load_scenario(config)
    assert targets_fingerprint(scenario) == targets_fingerprint(load_scenario('standard'))
    assert targets_fingerprint(scenario) != targets_fingerprint(load_scenario('obstacles8'))
    track = engine.target_track(load_scenario('standard'), 'unknown', 7, 2, steps=60, warmup=150)
    own = engine.run_once(scenario, 'unknown', 'sj', 7, 2, 60, 150, keep_trails=True)
    replayed = engine.run_once(scenario, 'unknown', 'sj', 7, 2, 60, 150, keep_trails=True, track=track)
    assert_same_run(own, replayed)


@pytest.mark.parametrize('case', ['known', 'unknown'])
@pytest.mark.parametrize('change', [{'unknown_target_obstacle': 'stay'}, {'emission_frame': 'screen'},
                                    {'source_speed': 0.0}, {'emission_rate': 0.3}])
@pytest.mark.parametrize('algorithm', ['random', 'parker'])
def test_a_run_on_its_track_equals_the_run_alone_for_every_target_rule(case, change, algorithm):
    """The rules the bundled configs leave at their defaults replay as exactly (random draws from its own rng)."""
    from mtd_core import engine
    scenario = dataclasses.replace(load_scenario('obstacles8'), **change)
    track = engine.target_track(scenario, case, 3, 1, steps=150, warmup=300)
    own = engine.run_once(scenario, case, algorithm, 3, 1, 150, 300, keep_trails=True)
    replayed = engine.run_once(scenario, case, algorithm, 3, 1, 150, 300, keep_trails=True, track=track)
    assert own.counts[:, 1:].sum() > 0                          # sensors saw targets: the test has something to compare
    assert_same_run(own, replayed)


def test_a_track_over_max_bytes_is_not_made_and_a_track_of_no_steps_replays():
    from mtd_core import engine
    scenario = load_scenario('standard')
    small = engine.target_track(scenario, 'unknown', 1, 0, steps=40, warmup=200)
    assert small is not None and 0 < small.rows.nbytes
    assert engine.target_track(scenario, 'unknown', 1, 0, steps=40, warmup=200,
                               max_bytes=small.rows.nbytes - 1) is None
    assert engine.target_track(scenario, 'unknown', 1, 0, steps=40, warmup=200, max_bytes=small.rows.nbytes) is not None
    empty = engine.target_track(scenario, 'unknown', 1, 0, steps=0, warmup=200)
    assert engine.run_once(scenario, 'unknown', 'parker', 1, 0, 0, 200, track=empty).counts.shape == (0, 6)


@pytest.mark.parametrize('field, value, moves_targets', [
    ('area', 700.0, True), ('obstacles', np.array([[10.0, 10.0, 50.0, 50.0]]), True), ('sources', ('top',), True),
    ('emission_rate', 0.2, True), ('target_speed', 3.0, True), ('source_speed', 9.0, True),
    ('unknown_target_obstacle', 'stay', True), ('emission_frame', 'screen', True), ('unknown_target_wall', 'stay', True),
    ('fov', geometry.as_fov(30.0), False), ('sensors', ((1.0, 1.0),), False), ('sensor_speed', 9.0, False),
    ('algorithms', {'parker': {}}, False)])
def test_the_targets_fingerprint_changes_with_what_moves_targets_alone(field, value, moves_targets):
    from mtd_core import engine
    from mtd_core.world import targets_fingerprint
    standard = load_scenario('standard')
    changed = dataclasses.replace(standard, **{field: value})
    assert (targets_fingerprint(changed) != targets_fingerprint(standard)) == moves_targets
    if not moves_targets:                 # and the targets do not move otherwise: the track is the same
        for case in ('known', 'unknown'):
            a, b = (engine.target_track(sc, case, 5, 0, steps=30, warmup=150) for sc in (standard, changed))
            assert np.array_equal(a.rows, b.rows) and np.array_equal(a.starts, b.starts)


#: Every Scenario field, by whether it may move targets (in targets_fingerprint) or not. A field added to
#: Scenario must be put in one of them, which makes its author decide whether the tracks must tell it apart.
MOVES_TARGETS = {'area', 'obstacles', 'sources', 'emission_rate', 'target_speed', 'source_speed',
                 'unknown_target_obstacle', 'emission_frame', 'unknown_target_wall'}
LEAVES_TARGETS = {'name', 'text', 'fov', 'sensors', 'sensor_speed', 'algorithms',
                  'steps', 'warmup'}           # steps and warm-up are the track's own (TargetTrack.first, .steps)


def test_every_scenario_field_is_either_in_the_targets_fingerprint_or_leaves_the_targets_alone():
    from mtd_core.scenario import Scenario
    fields = {f.name for f in dataclasses.fields(Scenario)}
    assert fields == MOVES_TARGETS | LEAVES_TARGETS and not MOVES_TARGETS & LEAVES_TARGETS, \
        f'classify {sorted(fields - MOVES_TARGETS - LEAVES_TARGETS)} here and in world.targets_fingerprint'


def test_unknown_case_targets_confined_by_the_wall_stay_in_the_area_and_the_default_lets_them_leave():
    from mtd_core import engine
    from mtd_core.scenario import with_overrides
    base = load_scenario('standard')
    confined = with_overrides(base, {'unknown_target_wall': 'stay'})
    assert (base.unknown_target_wall, confined.unknown_target_wall) == ('leave', 'stay')
    counts = {}
    for name, sc in (('leave', base), ('stay', confined)):
        world = World(sc, 'unknown', engine.world_rng(1, 0))
        emitted, alive = [], []
        for _ in range(1500):
            world.advance(np.zeros((sc.n_sensors, 2)))
            emitted.append(world.next_id)
            alive.append(len(world.targets))
            assert ((world.targets[:, 1:3] >= 0) & (world.targets[:, 1:3] <= sc.area)).all()
        counts[name] = (emitted[-1], alive[-1])
    assert counts['stay'][1] == counts['stay'][0]                    # none ever left
    assert counts['leave'][1] < 0.5 * counts['leave'][0]             # the default: most have left by now
    known = [engine.target_track(sc, 'known', 1, 0, steps=50, warmup=400) for sc in (base, confined)]
    assert np.array_equal(known[0].rows, known[1].rows)               # the known case is not touched
