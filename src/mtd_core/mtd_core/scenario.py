"""Scenario files: every parameter a run needs, validated with one-line errors.

A scenario is a YAML mapping. `load_scenario` accepts a path or the name of
a bundled scenario (`standard`, `fov75`, ...). Every problem raises
`ScenarioError` whose text names the file, the field and what is wrong, so
the command line can print one line and exit 2.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from . import geometry, geometry_kernels
from .algorithms import ParameterError, check_algorithm_params
from .checks import MAX_SEED, MAX_SENSORS, MAX_WARMUP, number_problem, short, steps_problem
from .jit import interpreted

SCENARIO_DIR = Path(__file__).parent / 'scenarios'
WALLS = ('top', 'left', 'bottom', 'right')
CASES = ('known', 'unknown')


class ScenarioError(ValueError):
    """A scenario file or field is wrong; str() is one line for the user."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    area: float
    fov: geometry.Fov         # shape and reach (half side or radius) of each sensor's view
    sensors: tuple            # ((x, y), ...) start positions
    obstacles: np.ndarray     # (M, 4) x1, y1, x2, y2
    sources: tuple            # walls the target sources stand on
    emission_rate: float      # lambda, targets per step per source
    target_speed: float       # distance per step
    sensor_speed: float       # distance per step, the most a sensor moves
    source_speed: float       # distance per step of a source in the unknown case
    steps: int                # measured steps per run
    warmup: int               # steps simulated before measuring
    algorithms: dict          # per-algorithm parameter overrides
    text: str = ''            # the YAML the scenario was read from, for bags
    unknown_target_obstacle: str = 'follow'   # unknown case, a target whose step is blocked: follow | stay (old)
    emission_frame: str = 'wall'            # what headings on [0, pi] are measured from: wall | screen
    unknown_target_wall: str = 'leave'      # unknown case, a target whose step leaves the area: leave | stay

    @property
    def n_sensors(self):
        return len(self.sensors)

    def source_points(self):
        """Nominal (known-case) source positions: the middle of each wall."""
        return np.array([geometry.wall_midpoint(w, self.area) for w in self.sources])


_FIELDS = {
    'name': str, 'description': str, 'area': float, 'fov': (float, dict), 'sensors': list,
    'obstacles': (dict, list), 'sources': list, 'emission_rate': float,
    'target_speed': float, 'sensor_speed': float, 'source_speed': float,
    'steps': int, 'warmup': int, 'algorithms': dict, 'unknown_target_obstacle': str,
    'emission_frame': str, 'unknown_target_wall': str,
}
UNKNOWN_TARGET_OBSTACLE = ('stay', 'follow')
UNKNOWN_TARGET_WALL = ('leave', 'stay')
#: The explicit FOV forms: shape -> the one size field it takes, and the reach it gives.
_FOV_SIZES = {'square': {'side': 0.5, 'half_width': 1.0}, 'circle': {'radius': 1.0}}
_REQUIRED = ('area', 'fov', 'sensors', 'obstacles', 'sources', 'emission_rate',
             'target_speed', 'sensor_speed', 'source_speed', 'steps', 'warmup')
_RANDOM_OBSTACLE_KEYS = {'count': int, 'seed': int, 'min_length': float, 'max_length': float,
                         'clearance': float}

#: Bytes of a scenario file, checked before parsing. The bundled files are under 2 KiB and a file
#: listing MAX_OBSTACLES segments and MAX_SENSORS starts in full is under 40 KiB; 1 MiB leaves room
#: for comments while a hostile file cannot make the parser hold much more than itself.
MAX_SCENARIO_BYTES = 1 << 20
#: Nesting of YAML collections: a scenario nests four deep (algorithms.sj.margin); deeper is not a scenario.
MAX_DEPTH = 16
#: Aliases (*name) a file may use: a scenario needs none, a "billion laughs" needs a few dozen.
MAX_ALIASES = 100
#: YAML nodes once every alias is expanded: what the checks and error messages walk over.
MAX_NODES = 100_000
#: Obstacles listed as segments, and drawn at random (each draw is tried up to 10000 times, so fewer).
MAX_OBSTACLES = 1000
MAX_RANDOM_OBSTACLES = 50
#: Draws random_obstacles tries in all: an impossible layout is refused in about a second, not minutes;
#: the bundled layouts need a few hundred.
MAX_OBSTACLE_DRAWS = 20_000
#: Area side: large enough for any layout, small enough that coordinates stay exact to far below a step.
MIN_AREA, MAX_AREA = 10.0, 1e5
#: At most this many FOV widths (and Krishna lattice cells, and target paths) across the area:
#: the region maps, lattices and target counts the algorithms build grow with it.
MAX_FOVS_ACROSS = 100
MAX_SENSOR_STEPS_ACROSS = 500
MAX_TARGET_STEPS_ACROSS = 1000


def scenario_names():
    return sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml'))


def resolve_path(name_or_path):
    path = Path(name_or_path)
    try:
        exists = path.exists()
    except (OSError, ValueError):   # a name too long for the file system, or holding a NUL
        exists = False
    if path.suffix in ('.yaml', '.yml') or exists:
        return path
    return SCENARIO_DIR / f'{name_or_path}.yaml'


def load_scenario(name_or_path):
    path = resolve_path(name_or_path)
    try:
        is_file = path.is_file()
    except (OSError, ValueError):
        is_file = False
    if not is_file:
        names = ', '.join(scenario_names())
        raise ScenarioError(f'{_cut(name_or_path)}: no such scenario file or bundled scenario (bundled: {names})')
    try:
        with open(path, 'rb') as f:
            raw = f.read(MAX_SCENARIO_BYTES + 1)
        _check_size(len(raw), path)
        text = raw.decode('utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f'{path}: cannot read: {exc}') from None
    return parse_scenario(text, str(path))


def _cut(text, limit=200):
    """A path or name cut for a one-line message."""
    text = ' '.join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _check_size(size, source):
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f'{source}: larger than {MAX_SCENARIO_BYTES >> 10} KiB, not a scenario file')


class _LimitedLoader(yaml.SafeLoader):
    """The safe loader with limits on nesting and aliases, checked while composing, before anything is built."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _TooBig(f'uses more than {MAX_ALIASES} aliases')
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _TooBig(f'nests deeper than {MAX_DEPTH} levels')
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _TooBig(Exception):
    """A YAML document beyond the limits; the message says which."""


def _expanded_nodes(node):
    """Nodes of the composed graph with every alias expanded; _TooBig past MAX_NODES or on a cycle."""
    sizes, open_nodes = {}, set()

    def size(n):
        key = id(n)
        if key in sizes:
            return sizes[key]
        if key in open_nodes:
            raise _TooBig('holds an alias to a collection inside itself')
        open_nodes.add(key)
        total = 1
        if isinstance(n, yaml.SequenceNode):
            total += sum(size(child) for child in n.value)
        elif isinstance(n, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in n.value)
        if total > MAX_NODES:
            raise _TooBig(f'holds more than {MAX_NODES} values once its aliases are expanded')
        open_nodes.discard(key)
        sizes[key] = total
        return total

    return size(node)


def _load_yaml(text, source):
    """yaml.safe_load within the limits: the same data for any document inside them."""
    if len(text) > MAX_SCENARIO_BYTES or len(text.encode('utf-8', 'surrogatepass')) > MAX_SCENARIO_BYTES:
        _check_size(MAX_SCENARIO_BYTES + 1, source)
    loader = None
    try:
        loader = _LimitedLoader(text)
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_nodes(node)
        return loader.construct_document(node)
    except _TooBig as exc:
        raise ScenarioError(f'{source}: not a scenario: the YAML {exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark else ''
        raise ScenarioError(f'{source}: not valid YAML{where}: {_cut(getattr(exc, "problem", None) or exc)}') from None
    except (ValueError, OverflowError, TypeError, RecursionError) as exc:
        raise ScenarioError(f'{source}: not valid YAML: {_cut(exc)}') from None
    finally:
        if loader is not None:
            loader.dispose()


def parse_scenario(text, source='<scenario>', legacy_fov=False):
    """A scenario from YAML text; `legacy_fov` reads a bare `fov: N` as a square of side N (bags made before 0.2)."""
    if not isinstance(text, str):
        raise ScenarioError(f'{source}: scenario text must be a string, got {type(text).__name__}')
    data = _load_yaml(text, source)
    return _build(data, source, text, legacy_fov)


def _fail(source, field, message):
    raise ScenarioError(f'{source}: field {short(field)}: {message}')


def _number(source, field, value, kind=float, positive=True, allow_zero=False, low=None, high=None):
    problem = number_problem(value, kind, positive, allow_zero, low, high)
    if problem:
        _fail(source, field, problem)
    return kind(value)


def _point(source, field, value):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        _fail(source, field, f'must be a pair [x, y], got {short(value)}')
    return tuple(_number(source, field, v, positive=False) for v in value)


def _build(data, source, text, legacy_fov=False):
    if not isinstance(data, dict):
        raise ScenarioError(f'{source}: must be a YAML mapping of fields, got {type(data).__name__}')
    for key in data:
        if key not in _FIELDS:
            _fail(source, key, f'unknown field (known: {", ".join(sorted(_FIELDS))})')
    for key in _REQUIRED:
        if key not in data:
            _fail(source, key, 'missing')
    for key, kind in _FIELDS.items():
        if key in data and kind in (str, list, dict) and not isinstance(data[key], kind):
            _fail(source, key, f'must be a {kind.__name__}, got {type(data[key]).__name__}')
    if not isinstance(data['obstacles'], (dict, list)):
        _fail(source, 'obstacles', f'must be a list of segments or a mapping (count, seed, ...), '
                                   f'got {type(data["obstacles"]).__name__}')

    area = _number(source, 'area', data['area'], low=MIN_AREA, high=MAX_AREA)
    fov = _fov(source, data['fov'], area, legacy_fov)
    blocked = data.get('unknown_target_obstacle', 'follow')
    if blocked not in UNKNOWN_TARGET_OBSTACLE:
        _fail(source, 'unknown_target_obstacle',
              f'must be one of {", ".join(UNKNOWN_TARGET_OBSTACLE)}, got {short(blocked)}')
    at_wall = data.get('unknown_target_wall', 'leave')
    if at_wall not in UNKNOWN_TARGET_WALL:
        _fail(source, 'unknown_target_wall', f'must be one of {", ".join(UNKNOWN_TARGET_WALL)}, got {short(at_wall)}')
    frame = data.get('emission_frame', 'wall')
    if frame not in geometry.EMISSION_FRAMES:
        _fail(source, 'emission_frame', f'must be one of {", ".join(geometry.EMISSION_FRAMES)}, got {short(frame)}')
    steps = _number(source, 'steps', data['steps'], int)
    warmup = _number(source, 'warmup', data['warmup'], int, allow_zero=True, high=MAX_WARMUP)
    lowest = {'target_speed': area / MAX_TARGET_STEPS_ACROSS, 'sensor_speed': area / MAX_SENSOR_STEPS_ACROSS}
    rates = {k: _number(source, k, data[k], allow_zero=(k == 'source_speed'), low=lowest.get(k), high=area)
             for k in ('emission_rate', 'target_speed', 'sensor_speed', 'source_speed')}
    if rates['emission_rate'] > 1:
        _fail(source, 'emission_rate', f'is a probability per step and must be at most 1, got {rates["emission_rate"]}')

    sources = data['sources']
    if not sources:
        _fail(source, 'sources', 'must name at least one wall')
    for i, wall in enumerate(sources):
        if not isinstance(wall, str) or wall not in WALLS:
            _fail(source, f'sources[{i}]', f'must be one of {", ".join(WALLS)}, got {short(wall)}')
    if len(set(sources)) != len(sources):
        _fail(source, 'sources', f'names a wall twice: {short(sources)}')

    if not data['sensors']:
        _fail(source, 'sensors', 'must list at least one start position')
    if len(data['sensors']) > MAX_SENSORS:
        _fail(source, 'sensors', f'lists {len(data["sensors"])} start positions, at most {MAX_SENSORS} are allowed')
    problem = steps_problem(steps, len(data['sensors']))
    if problem:
        _fail(source, 'steps', problem)
    sensors = tuple(_point(source, f'sensors[{i}]', p) for i, p in enumerate(data['sensors']))
    for i, (x, y) in enumerate(sensors):
        if not (0 <= x <= area and 0 <= y <= area):
            _fail(source, f'sensors[{i}]', f'({x}, {y}) is outside the area [0, {area}]')

    obstacles = _obstacles(source, data['obstacles'], area, sensors)
    if len(obstacles):
        clearance = geometry.point_segment_distance(np.array(sensors), obstacles).min(axis=1)
        for i, gap in enumerate(clearance):
            if gap < 1.0:
                _fail(source, f'sensors[{i}]', f'{sensors[i]} lies on an obstacle')

    algorithms = data.get('algorithms', {})
    try:
        check_algorithm_params(algorithms, area=area, fov=fov, sensor_speed=rates['sensor_speed'],
                               n_sensors=len(sensors))
    except ParameterError as exc:
        _fail(source, exc.field, exc.problem)

    name = data.get('name', Path(source).stem)
    if not isinstance(name, str) or not name:
        _fail(source, 'name', 'must be a non-empty string')
    return Scenario(name=name, area=area, fov=fov, sensors=sensors, obstacles=obstacles,
                    sources=tuple(sources), steps=steps, warmup=warmup,
                    algorithms=algorithms, text=text, unknown_target_obstacle=blocked,
                    emission_frame=frame, unknown_target_wall=at_wall, **rates)


def check_algorithm(scenario, algorithm):
    """ScenarioError when `algorithm`, with the scenario's parameters or its defaults, cannot run on this scenario.

    A scenario's `algorithms` block is checked when it is read; an algorithm
    that block does not name runs on its defaults, whose lattices and grids
    may still be too large for the area, so a run checks it again.
    """
    params = {algorithm: scenario.algorithms.get(algorithm, {})}
    try:
        check_algorithm_params(params, area=scenario.area, fov=scenario.fov, sensor_speed=scenario.sensor_speed,
                               n_sensors=scenario.n_sensors)
    except ParameterError as exc:
        raise ScenarioError(f'{scenario.name}: field {short(exc.field)}: {exc.problem}') from None


def _fov(source, spec, area, legacy=False):
    """`fov: {shape: square, side: S}`, `{shape: square, half_width: H}` or `{shape: circle, radius: R}`.

    A bare number could be read as a side or as a range, so it is refused,
    except in bags recorded before the reading was made explicit (`legacy`),
    which meant the side of a square.
    """
    if not isinstance(spec, dict):
        if not legacy:
            if isinstance(spec, bool) or not isinstance(spec, (int, float)):
                _fail(source, 'fov', f'must be a mapping such as {{shape: square, half_width: 60}}, '
                                     f'got {type(spec).__name__} {short(spec)}')
            _fail(source, 'fov', f'must name its size, e.g. {{shape: square, half_width: {short(spec)}}} (a sensing '
                                 f'range) or {{shape: square, side: {short(spec)}}}, got a bare {short(spec)}')
        side = _number(source, 'fov', spec, low=area / MAX_FOVS_ACROSS)
        if side > area:
            _fail(source, 'fov', f'must not exceed the area side {area}, got {side}')
        return geometry.Fov('square', side / 2.0)
    shape = spec.get('shape')
    if not isinstance(shape, str) or shape not in _FOV_SIZES:
        _fail(source, 'fov.shape', f'must be one of {", ".join(_FOV_SIZES)}, got {short(shape)}')
    sizes = _FOV_SIZES[shape]
    for key in spec:
        if key != 'shape' and key not in sizes:
            _fail(source, f'fov.{key}', f'not a size of a {shape} (use exactly one of: {", ".join(sizes)})')
    given = [k for k in sizes if k in spec]
    if len(given) != 1:
        _fail(source, 'fov', f'a {shape} takes exactly one of {", ".join(sizes)}, got {len(given)}')
    key = given[0]
    reach = _number(source, f'fov.{key}', spec[key], low=area / MAX_FOVS_ACROSS / 2 / sizes[key]) * sizes[key]
    if 2 * reach > area:
        _fail(source, f'fov.{key}', f'the FOV must not be wider than the area side {area}, got width {2 * reach:g}')
    return geometry.Fov(shape, reach)


def scenario_yaml(scenario, description=''):
    """A YAML text that parses back to exactly `scenario`: obstacles written out as segments.

    The bundled files draw their obstacles at random with the sensors' starts
    as clearance points, so a file with other sensors would draw other
    obstacles; listing the segments keeps the environment identical.
    """
    data = {'name': scenario.name, 'description': description,
            'area': scenario.area, 'fov': scenario.fov.as_dict(), 'sensors': [list(p) for p in scenario.sensors],
            'obstacles': [[float(v) for v in seg] for seg in scenario.obstacles], 'sources': list(scenario.sources),
            'emission_rate': scenario.emission_rate, 'target_speed': scenario.target_speed,
            'sensor_speed': scenario.sensor_speed, 'source_speed': scenario.source_speed,
            'emission_frame': scenario.emission_frame, 'unknown_target_obstacle': scenario.unknown_target_obstacle,
            'unknown_target_wall': scenario.unknown_target_wall,
            'steps': scenario.steps, 'warmup': scenario.warmup}
    if scenario.algorithms:
        data['algorithms'] = scenario.algorithms
    return yaml.safe_dump(data, sort_keys=False)


def with_overrides(scenario, overrides):
    """The scenario with some fields replaced, checked as a scenario file is.

    `overrides` maps dotted field names to values: `fov`, `sensor_speed`,
    `obstacles.count`, `algorithms.sj.margin`, ... A name the scenario format
    does not know, or a value it does not accept, raises ScenarioError whose
    line names the override.
    """
    if not overrides:
        return scenario
    data = yaml.safe_load(scenario.text) if scenario.text else None
    if not isinstance(data, dict):
        raise ScenarioError(f'{scenario.name}: has no scenario text to override')
    for key, value in overrides.items():
        parts = key.split('.')
        if not all(parts):
            raise ScenarioError(f'--set {key}: not a field name')
        if parts[0] not in _FIELDS:
            raise ScenarioError(f'--set {key}: unknown field {parts[0]!r} (known: {", ".join(sorted(_FIELDS))})')
        node = data
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f'--set {key}: {".".join(parts[:depth + 1])} is not a mapping of fields')
        node[parts[-1]] = value
    label = ', '.join(f'{k}={v}' for k, v in overrides.items())
    return dataclasses.replace(parse_scenario(yaml.safe_dump(data, sort_keys=False), f'{scenario.name} with {label}'),
                               name=scenario.name)


def _obstacles(source, spec, area, sensors):
    if isinstance(spec, list):
        if len(spec) > MAX_OBSTACLES:
            _fail(source, 'obstacles', f'lists {len(spec)} segments, at most {MAX_OBSTACLES} are allowed')
        segments = []
        for i, seg in enumerate(spec):
            field = f'obstacles[{i}]'
            if not isinstance(seg, (list, tuple)) or len(seg) != 4:
                _fail(source, field, f'must be [x1, y1, x2, y2], got {short(seg)}')
            coords = [_number(source, field, v, positive=False) for v in seg]
            if not all(0 <= v <= area for v in coords):
                _fail(source, field, f'{short(coords)} leaves the area [0, {area}]')
            if math.hypot(coords[2] - coords[0], coords[3] - coords[1]) == 0:
                _fail(source, field, 'has zero length')
            segments.append(coords)
        return geometry.as_segments(segments)
    for key in spec:
        if key not in _RANDOM_OBSTACLE_KEYS:
            _fail(source, f'obstacles.{key}', f'unknown field (known: {", ".join(_RANDOM_OBSTACLE_KEYS)})')
    for key in ('count', 'seed'):
        if key not in spec:
            _fail(source, f'obstacles.{key}', 'missing')
    count = _number(source, 'obstacles.count', spec['count'], int, allow_zero=True, high=MAX_RANDOM_OBSTACLES)
    seed = _number(source, 'obstacles.seed', spec['seed'], int, allow_zero=True, high=MAX_SEED)
    diagonal = area * math.sqrt(2.0)
    lo = _number(source, 'obstacles.min_length', spec.get('min_length', area / 15), high=diagonal)
    hi = _number(source, 'obstacles.max_length', spec.get('max_length', area / 4), high=diagonal)
    clearance = _number(source, 'obstacles.clearance', spec.get('clearance', area / 30), allow_zero=True,
                        high=area / 2)
    if lo > hi:
        _fail(source, 'obstacles.min_length', f'{lo} exceeds max_length {hi}')
    segments = random_obstacles(count, seed, area, lo, hi, clearance, sensors)
    if len(segments) < count:
        _fail(source, 'obstacles', f'could not place {count} obstacles with clearance {clearance} '
                                   f'in {_obstacle_draws(count)} draws')
    return segments


def _obstacle_draws(count):
    return min(10000 * max(count, 1), MAX_OBSTACLE_DRAWS)


def random_obstacles(count, seed, area, min_length, max_length, clearance, sensors):
    """Segments of random length, orientation and position, as in the paper.

    Drawn from their own seed so that one scenario is one environment for
    every run and algorithm. A draw is rejected if it leaves the area, comes
    within `clearance` of a sensor's start, the walls or another obstacle.
    Fewer than `count` segments when the draws run out; the caller names the file.
    """
    rng = np.random.default_rng(seed)
    points = np.array(sensors, dtype=float)
    segments = np.zeros((0, 4))
    for _ in range(_obstacle_draws(count)):
        if len(segments) == count:
            break
        length = rng.uniform(min_length, max_length)
        angle = rng.uniform(0, np.pi)
        cx, cy = rng.uniform(0, area, size=2)
        dx, dy = np.cos(angle) * length / 2, np.sin(angle) * length / 2
        seg = np.array([[cx - dx, cy - dy, cx + dx, cy + dy]])
        ends = seg.reshape(2, 2)
        if ends.min() < clearance or ends.max() > area - clearance:
            continue
        if geometry.point_segment_distance(points, seg).min() < clearance:
            continue
        if len(segments) and _segment_gap(seg[0], segments) < clearance:
            continue
        segments = np.vstack([segments, seg])
    return segments


def _segment_gap(seg, others):
    crosses = interpreted(geometry_kernels.crosses)     # every process places the layout: no numba for it
    px, py, qx, qy = seg.tolist()
    if any(crosses(px, py, qx, qy, *other) for other in others.tolist()):
        return 0.0
    ends = np.vstack([others[:, 0:2], others[:, 2:4]])
    d1 = geometry.point_segment_distance(seg.reshape(2, 2), others).min()
    d2 = geometry.point_segment_distance(ends, seg[None, :]).min()
    return min(d1, d2)
