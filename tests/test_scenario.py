"""Every kind of bad scenario file: one line naming file and field, exit code 2, no traceback."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from mtd_core.geometry import Fov
from mtd_core.scenario import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario, scenario_names

STANDARD = (SCENARIO_DIR / 'standard.yaml').read_text()
FOV_LINE = re.search(r'^fov: .*$', STANDARD, re.M).group(0)


def test_bundled_scenarios_are_the_paper_grid_and_the_50_sensor_cost_case():
    assert scenario_names() == sorted(['standard', 'fov75', 'fov30', 'sensors7', 'obstacles8',
                                       'no_obstacles', 'sources4', 'sensors50'])
    grid = {name: load_scenario(name) for name in scenario_names()}
    assert grid['standard'].fov == Fov('square', 60.0) and grid['standard'].n_sensors == 5
    assert len(grid['standard'].obstacles) == 5 and grid['standard'].sources == ('top', 'left')
    assert grid['fov75'].fov.reach == 75 and grid['fov30'].fov.reach == 30
    assert all(s.unknown_target_obstacle == 'follow' and s.emission_frame == 'wall' and s.unknown_target_wall == 'leave'
               for s in grid.values())
    assert grid['sensors7'].n_sensors == 7
    assert len(grid['obstacles8'].obstacles) == 8
    assert (grid['obstacles8'].obstacles[:5] == grid['standard'].obstacles).all()
    assert len(grid['no_obstacles'].obstacles) == 0
    assert len(grid['sources4'].sources) == 4
    # Ten times the sensors and ten times each source's lambda in standard's area and environment.
    big = grid['sensors50']
    assert big.n_sensors == 50 and len(set(big.sensors)) == 50 and big.sensors[:5] == grid['standard'].sensors
    assert big.emission_rate == 10 * grid['standard'].emission_rate and big.area == grid['standard'].area
    assert (big.obstacles == grid['standard'].obstacles).all() and big.sources == grid['standard'].sources


def _replace(old, new):
    assert old in STANDARD
    return STANDARD.replace(old, new)


BAD = {
    'unknown key': (STANDARD + 'colour: blue\n', "field 'colour': unknown field"),
    'missing field': (_replace(FOV_LINE, ''), "field 'fov': missing"),
    'wrong type': (_replace(FOV_LINE, 'fov: wide'), "field 'fov': must be a mapping"),
    'fov shape': (_replace(FOV_LINE, 'fov: {shape: hexagon, side: 60}'), "field 'fov.shape': must be one of square, circle"),
    'fov without size': (_replace(FOV_LINE, 'fov: {shape: square}'), "field 'fov': a square takes exactly one of side, half_width"),
    'fov two sizes': (_replace(FOV_LINE, 'fov: {shape: square, side: 60, half_width: 30}'), "field 'fov': a square takes exactly one"),
    'fov size of another shape': (_replace(FOV_LINE, 'fov: {shape: circle, side: 60}'), "field 'fov.side': not a size of a circle"),
    'fov negative radius': (_replace(FOV_LINE, 'fov: {shape: circle, radius: -1}'), "field 'fov.radius': must be positive"),
    'fov wider than area': (_replace(FOV_LINE, 'fov: {shape: square, half_width: 400}'), "field 'fov.half_width': the FOV must not be wider"),
    'unknown target obstacle': (STANDARD + 'unknown_target_obstacle: jump\n', "field 'unknown_target_obstacle': must be one of stay, follow"),
    'unknown target wall': (STANDARD + 'unknown_target_wall: bounce\n', "field 'unknown_target_wall': must be one of leave, stay"),
    'sj urgency': (STANDARD + 'algorithms: {sj: {urgency: fast}}\n', "field 'algorithms.sj.urgency': must be one of surplus, ratio"),
    'sj peers': (STANDARD + 'algorithms: {sj: {peers: none}}\n', "field 'algorithms.sj.peers': must be one of use, ignore"),
    'boolean as number': (_replace('steps: 1000', 'steps: true'), "field 'steps': must be a number"),
    'negative size': (_replace('area: 600.0', 'area: -600'), "field 'area': must be positive"),
    'zero fov': (_replace(FOV_LINE, 'fov: {shape: square, side: 0}'), "field 'fov.side': must be positive"),
    'bare fov': (_replace(FOV_LINE, 'fov: 60'), "field 'fov': must name its size"),
    'fraction of steps': (_replace('steps: 1000', 'steps: 10.5'), "field 'steps': must be a whole number"),
    'infinite rate': (_replace('emission_rate: 0.025', 'emission_rate: .inf'), "field 'emission_rate': must be finite"),
    'rate above one': (_replace('emission_rate: 0.025', 'emission_rate: 3'), "field 'emission_rate'"),
    'fov larger than area': (_replace(FOV_LINE, 'fov: {shape: square, side: 700}'), 'must not be wider than the area'),
    'sensor outside': (_replace('[540.0, 60.0]', '[640.0, 60.0]'), "field 'sensors[1]': (640.0, 60.0) is outside"),
    'sensor not a pair': (_replace('[540.0, 60.0]', '[540.0]'), "field 'sensors[1]': must be a pair"),
    'no sensors': (_replace('  - [60.0, 60.0]\n  - [540.0, 60.0]\n  - [60.0, 540.0]\n  - [540.0, 540.0]\n  - [300.0, 300.0]', ' []'), "field 'sensors'"),
    'sensor on an obstacle': (_replace('''obstacles:               # random length, orientation and position, drawn from their own seed
  count: 5
  seed: 1
  min_length: 40.0
  max_length: 150.0
  clearance: 20.0''', 'obstacles: [[300.0, 250.0, 300.0, 350.0]]'), "field 'sensors[4]': (300.0, 300.0) lies on an obstacle"),
    'obstacle leaving the area': (_replace('  count: 5\n  seed: 1\n  min_length: 40.0\n  max_length: 150.0\n  clearance: 20.0',
                                           '  - [10, 10, 900, 10]').replace('obstacles:               # random length, orientation and position, drawn from their own seed\n', 'obstacles:\n'),
                                  "field 'obstacles[0]'"),
    'zero-length obstacle': (_replace('  count: 5\n  seed: 1\n  min_length: 40.0\n  max_length: 150.0\n  clearance: 20.0',
                                      '  - [10, 10, 10, 10]').replace('obstacles:               # random length, orientation and position, drawn from their own seed\n', 'obstacles:\n'),
                             "field 'obstacles[0]': has zero length"),
    'unknown obstacle option': (_replace('  count: 5', '  count: 5\n  shape: round'), "field 'obstacles.shape': unknown field"),
    'bad wall': (_replace('sources: [top, left]', 'sources: [top, ceiling]'), "field 'sources[1]': must be one of"),
    'wall twice': (_replace('sources: [top, left]', 'sources: [top, top]'), "field 'sources': names a wall twice"),
    'unknown algorithm': (STANDARD + 'algorithms:\n  magic: {}\n', "field 'algorithms.magic': unknown algorithm"),
    'unknown algorithm parameter': (STANDARD + 'algorithms:\n  random:\n    speed: 3\n', "field 'algorithms.random.speed': unknown parameter"),
    'algorithm parameter of the wrong type': (STANDARD + 'algorithms:\n  random:\n    turn_probability: often\n',
                                              "field 'algorithms.random.turn_probability': must be a number"),
    'not a mapping': ('- just\n- a list\n', 'must be a YAML mapping'),
    'not YAML': ('area: [600\nfov: 60\n', 'not valid YAML'),
}


def test_fov_forms_name_their_size(tmp_path):
    forms = {'fov: {shape: square, side: 60}': ('square', 30.0),
             'fov: {shape: square, half_width: 60}': ('square', 60.0), 'fov: {shape: circle, radius: 60}': ('circle', 60.0)}
    for line, (shape, reach) in forms.items():
        path = tmp_path / 'fov.yaml'
        path.write_text(_replace(FOV_LINE, line))
        fov = load_scenario(str(path)).fov
        assert (fov.shape, fov.reach) == (shape, reach), line


@pytest.mark.parametrize('kind', sorted(BAD))
def test_bad_scenario_is_rejected_with_a_field_message(kind, tmp_path):
    text, expected = BAD[kind]
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    message = str(err.value)
    assert expected in message
    assert message.startswith(str(path))
    assert '\n' not in message


@pytest.mark.parametrize('kind', ['unknown key', 'sensor outside', 'not YAML', 'wrong type'])
def test_cli_prints_one_line_and_exits_2(kind, tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text(BAD[kind][0])
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'sim', '--scenario', str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ''
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr
    assert BAD[kind][1] in lines[0]


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match='no such scenario'):
        load_scenario(str(tmp_path / 'absent.yaml'))
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'\xff\xfe\x00\x01')
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(str(binary))


def test_explicit_obstacles_and_overrides_load(tmp_path):
    text = _replace('  count: 5\n  seed: 1\n  min_length: 40.0\n  max_length: 150.0\n  clearance: 20.0',
                    '  - [100, 100, 200, 150]').replace(
        'obstacles:               # random length, orientation and position, drawn from their own seed\n', 'obstacles:\n')
    text += 'algorithms:\n  random:\n    turn_probability: 0.2\n'
    path = tmp_path / 'ok.yaml'
    path.write_text(text)
    s = load_scenario(path)
    assert s.obstacles.tolist() == [[100, 100, 200, 150]]
    assert s.algorithms == {'random': {'turn_probability': 0.2}}
    assert Path(path).read_text() == s.text


def test_a_bare_fov_is_read_as_a_side_only_for_old_bags():
    old = _replace(FOV_LINE, 'fov: 60.0')
    with pytest.raises(ScenarioError, match='must name its size'):
        parse_scenario(old, 'old.yaml')
    fov = parse_scenario(old, 'bag (embedded scenario)', legacy_fov=True).fov
    assert (fov.shape, fov.reach) == ('square', 30.0)
