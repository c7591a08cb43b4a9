"""Property-based fuzzing of every input path: scenario documents, CLI arguments, CDR bytes, corrupted bags.

Each property is what the command line promises for any input: a result,
or one line and exit 2; never a traceback, a hang or unbounded memory.
Example counts come from the Hypothesis profile (tests/conftest.py):
bounded in `make test`, HYPOTHESIS_PROFILE=nightly for thousands.
"""

import contextlib
import io
import json
import os
import re
import resource
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from hypothesis import example, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String, UInt32MultiArray
from visualization_msgs.msg import Marker

from mtd_bringup import cli, progress, replay
from mtd_core import checks
from mtd_core.packets import ROW_DTYPE, PeerMessage
from mtd_core.scenario import MAX_SCENARIO_BYTES, SCENARIO_DIR, Scenario, ScenarioError, load_scenario, parse_scenario
from mtd_core.world import Snapshot
from mtd_interfaces import bag, cdr, convert

EXAMPLES = hsettings.default.max_examples
STANDARD = (SCENARIO_DIR / 'standard.yaml').read_text()
STANDARD_DATA = yaml.safe_load(STANDARD)
#: Longest one-line message a hostile input may cause: the file name plus a few cut values.
LONGEST = 600


class TookTooLong(AssertionError):
    """A time limit ran out (SIGALRM); a test that judges long work catches it."""


@contextlib.contextmanager
def time_limit(seconds, wall=None):
    """Fail instead of hanging: raise in the test's thread after `seconds` of CPU time or `wall` seconds of wall time.

    The work a call does is judged in CPU time (ITIMER_PROF), whatever the
    machine's load: at nice 19 beside busy jobs, a minute of wall time can
    be a few seconds of work. The wall-clock limit (default ten times as
    long, at least 300 s) catches a call that waits forever.
    """
    wall = wall or max(10 * seconds, 300)

    def expired(signum, frame):
        raise TookTooLong(f'took longer than {seconds} s of CPU' if signum == signal.SIGPROF
                          else f'took longer than {wall} s of wall time')
    old = {sig: signal.signal(sig, expired) for sig in (signal.SIGPROF, signal.SIGALRM)}
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, wall)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _cpu_limit():
    resource.setrlimit(resource.RLIMIT_CPU, (CPU_LIMIT_S, CPU_LIMIT_S))


#: A command's own process, bounded by the CPU it takes (SIGXCPU past CPU_LIMIT_S), not by the clock: `make fuzz`
#: runs at nice 19, and on a busy host a refusal's imports alone outlasted a 120 s wall limit (10 failures,
#: 2026-12-20). The wall limit is left for a process that hangs without computing.
CPU_LIMIT_S = 60
CPU_BOUNDED = dict(preexec_fn=_cpu_limit, timeout=1800)


def one_line_error(text, source=''):
    assert '\n' not in text and 'Traceback' not in text, text
    assert len(text) <= LONGEST + len(source), text


# --- scenario documents ----------------------------------------------------------------

SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-2 ** 70, 2 ** 70),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=80),
                    st.sampled_from(['top', 'left', 'square', 'circle', 'follow', 'stay', 'screen', '', 'x' * 500]))
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=12), inner,
                                                                                           max_size=5), max_leaves=30)
FIELDS = sorted(STANDARD_DATA) + ['algorithms', 'fov.radius', 'fov.side', 'obstacles.count', 'obstacles.seed',
                                  'obstacles.clearance', 'sensors.0', 'sources.1', 'colour']
PARAMS = [f'algorithms.{a}.{p}' for a, ps in {
    'parker': ['do1', 'do2', 'do3', 'do4', 'dr1', 'dr2', 'w_target', 'w_shared', 'turn_probability'],
    'sj': ['region_cell', 'min_region', 'hop_cost', 'margin', 'keep', 'shared_weight', 'repel_range', 'w_repel'],
    'krishna': ['horizon', 'cell', 'density_cell', 'overlap_penalty', 'rays', 'transit_samples', 'partial_cells'],
    'random': ['turn_probability'], 'local': ['do1', 'dr2']}.items() for p in ps]
NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2 ** 64, 2 ** 64),
                    st.sampled_from([0, 1, -1, 0.5, 1e-9, 1e9, 10 ** 6, 10 ** 7, 2 ** 63]))


def _set(data, dotted, value):
    node = data
    parts = dotted.split('.')
    for part in parts[:-1]:
        if isinstance(node, list):
            if not part.isdigit():        # an earlier change made this field a list: no such sub-field
                return
            index = int(part)
            if index >= len(node):
                return
            node = node[index]
            continue
        if not isinstance(node.get(part), (dict, list)):
            node[part] = {}
        node = node[part]
    last = parts[-1]
    if isinstance(node, list):
        if last.isdigit() and int(last) < len(node):      # a list made by an earlier change has no named field
            node[int(last)] = value
    else:
        node[last] = value


def check_scenario_text(text):
    """Parse `text`: a Scenario, or a one-line ScenarioError naming the source, in bounded time."""
    with time_limit(20):
        try:
            result = parse_scenario(text, 'fuzz.yaml')
        except ScenarioError as exc:
            message = str(exc)
            assert message.startswith('fuzz.yaml: '), message
            one_line_error(message)
            return None
    assert isinstance(result, Scenario)
    assert result.n_sensors <= checks.MAX_SENSORS and result.steps <= checks.max_steps(result.n_sensors)
    return result


@example(changes=[('obstacles.clearance', 136)])      # issue 24: the layout error did not name the file
@example(changes=[('obstacles', []), ('obstacles.count', 0.0)])     # nightly: the test's own _set failed on it
@given(st.lists(st.tuples(st.sampled_from(FIELDS + PARAMS), VALUES | NUMBERS), min_size=1, max_size=4))
def test_fuzzed_scenario_fields_give_a_scenario_or_one_line(changes):
    data = yaml.safe_load(STANDARD)
    for field, value in changes:
        _set(data, field, value)
    check_scenario_text(yaml.safe_dump(data, sort_keys=False))


@given(st.lists(st.tuples(st.sampled_from(PARAMS), NUMBERS), min_size=1, max_size=5))
def test_fuzzed_algorithm_parameters_are_bounded(changes):
    data = yaml.safe_load(STANDARD)
    for field, value in changes:
        _set(data, field, value)
    check_scenario_text(yaml.safe_dump(data, sort_keys=False))


YAML_BITS = st.sampled_from(['[', ']', '{', '}', '&a ', '*a', '&b ', '*b', ', ', ': ', '- ', '\n', '  ', '!!str ',
                             '!!python/object ', '? ', '|', '>', '"', "'", '#', '%YAML 1.1\n', '---\n', '...\n',
                             'area', 'sensors', '1e999', '0x1F', '.inf', '.nan', '9' * 5000, '\t', '\x00', '\ufeff'])


@given(st.one_of(st.text(max_size=300), st.lists(YAML_BITS, max_size=200).map(''.join),
                 st.tuples(st.sampled_from(sorted(STANDARD_DATA)), st.lists(YAML_BITS, max_size=60).map(''.join))
                 .map(lambda kv: STANDARD + f'\n{kv[0]}: {kv[1]}\n')))
def test_fuzzed_yaml_text_gives_a_scenario_or_one_line(text):
    check_scenario_text(text)


def laughs(levels, width):
    lines = ['a0: &a0 [lol]']
    lines += [f'a{i}: &a{i} [{", ".join([f"*a{i - 1}"] * width)}]' for i in range(1, levels)]
    return '\n'.join(lines) + f'\nsensors: *a{levels - 1}\n'


@pytest.mark.parametrize('text, expected', [
    (laughs(9, 9), 'values once its aliases are expanded'),
    (laughs(3, 60), 'aliases'),
    ('a: ' + '[' * 5000 + ']' * 5000, 'nests deeper than'),
    ('a: ' + '{b: ' * 100 + '1' + '}' * 100, 'nests deeper than'),
    ('a: &x [*x]\n', 'inside itself'),
    (STANDARD + '#' * MAX_SCENARIO_BYTES, 'larger than 1024 KiB'),
    (STANDARD.replace('steps: 1000 ', 'steps: ' + '9' * 5000 + ' '), 'not valid YAML'),
])
def test_hostile_yaml_is_refused_before_it_is_built(text, expected):
    with time_limit(10):
        with pytest.raises(ScenarioError, match=expected) as err:
            parse_scenario(text, 'fuzz.yaml')
    one_line_error(str(err.value))


def test_an_oversized_file_is_refused_by_its_size_before_it_is_read(tmp_path):
    path = tmp_path / 'big.yaml'
    path.write_bytes(b'#' * (MAX_SCENARIO_BYTES + 1))
    with pytest.raises(ScenarioError, match='larger than 1024 KiB'):
        load_scenario(str(path))
    path.write_bytes(STANDARD.encode() + b'#' * (MAX_SCENARIO_BYTES - len(STANDARD.encode())))
    assert load_scenario(str(path)).name == 'standard'


BOUNDS = [
    ('area', 5.0, 'at least 10'), ('area', 1e6, 'at most 100000'), ('sensor_speed', 0.5, 'at least 1.2'),
    ('sensor_speed', 601.0, 'at most 600'), ('target_speed', 0.1, 'at least 0.6'), ('source_speed', 1e4, 'at most 600'),
    ('warmup', 2_000_000, 'at most 1000000'), ('steps', 2_000_000, 'more than a run may keep'),
    ('fov', {'shape': 'circle', 'radius': 1.0}, 'at least 3'),
    ('obstacles.count', 51, 'at most 50'), ('obstacles.seed', 2 ** 63, 'at most 9223372036854775807'),
    ('obstacles.clearance', 301.0, 'at most 300'), ('obstacles.max_length', 1e4, 'at most 848.5'),
    ('sensors', [[1.0 + i, 1.0] for i in range(65)], 'at most 64'),
    ('obstacles', [[1.0, 1.0, 2.0, 2.0] for _ in range(1001)], 'at most 1000'),
    ('algorithms.parker.do1', 0.5, 'must be at most do2'), ('algorithms.parker.dr1', 0.9, 'must be at most dr2'),
    ('algorithms.parker.w_target', 1e3, 'at most 100'), ('algorithms.parker.turn_probability', 1.5, 'at most 1'),
    ('algorithms.sj.shared_weight', -1.0, 'at least 0'), ('algorithms.sj.w_repel', 101.0, 'at most 100'),
    ('algorithms.sj.region_cell', 0.01, 'grid cells across'), ('algorithms.krishna.horizon', 0, 'at least 1'),
    ('algorithms.krishna.rays', 10 ** 7, 'at most 200000'), ('algorithms.krishna.density_cell', 1.0, 'density cells'),
    ('algorithms.krishna.cell', 0.1, 'lattice nodes across'), ('algorithms.krishna.cell', 5.0, 'diagonal is one step'),
]


@pytest.mark.parametrize('field, value, expected', BOUNDS, ids=[f'{f}={str(v)[:12]}' for f, v, _ in BOUNDS])
def test_every_numeric_field_has_a_bound(field, value, expected):
    data = yaml.safe_load(STANDARD)
    _set(data, field, value)
    if field == 'obstacles':
        data['sensors'] = [[300.0, 300.0]]
    with pytest.raises(ScenarioError, match=expected.replace('.', r'\.')) as err:
        parse_scenario(yaml.safe_dump(data), 'fuzz.yaml')
    one_line_error(str(err.value))


def test_long_values_are_cut_in_messages():
    data = yaml.safe_load(STANDARD)
    data['emission_frame'] = 'x' * 10_000
    with pytest.raises(ScenarioError) as err:
        parse_scenario(yaml.safe_dump(data), 'fuzz.yaml')
    assert str(err.value).endswith("got 'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...")
    assert len(str(err.value)) < 150


def test_an_impossible_random_layout_is_refused_in_bounded_time():
    data = yaml.safe_load(STANDARD)
    data['obstacles'].update(count=50, clearance=60.0)
    started = time.process_time()          # the work, not the wall time a loaded machine gives it
    with pytest.raises(ScenarioError, match="^fuzz.yaml: field 'obstacles': could not place 50 obstacles"):
        parse_scenario(yaml.safe_dump(data), 'fuzz.yaml')
    assert time.process_time() - started < 10


# --- CLI argument lists ----------------------------------------------------------------

def run_cli(argv, seconds=60, judged=False):
    """cli.main in this process: (exit code, stdout, stderr), within `seconds` of CPU.

    `judged`: a call that spends them, or the wall-clock limit (a machine so
    loaded that it gets almost no CPU), is stopped and given code None, for
    the caller to judge by what it said.
    """
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            with time_limit(seconds):
                code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
        except TookTooLong:
            if not judged:
                raise
            code = None
    return code, out.getvalue(), err.getvalue()


def assert_clean_exit(code, err, command):
    assert code in (0, 2), (code, err)
    assert 'Traceback' not in err, err
    if code == 2:
        lines = [line for line in err.strip().splitlines() if not PROGRESS_LINE.match(line)]
        assert len(lines) == 1 and lines[0].startswith('mtd'), err
        assert len(lines[0]) <= 1200, err


#: A line of mtd's progress off a terminal (mtd_bringup.progress): at every tenth of the runs, and the heartbeat.
PROGRESS_LINE = re.compile(r'^[\w/]+: \d+/\d+(, .+,)? after \d+ s(, eta \d+ s)?$')
#: The sim fuzz test's heartbeat (wall seconds) and the CPU seconds it lets a run work before it judges it by what
#: it said.
HEARTBEAT, JUDGED_AFTER = 1.0, 5


HOSTILE = st.one_of(st.text(max_size=40), st.sampled_from(
    ['-1', '0', '1', '2', 'nan', 'inf', '-inf', '1e308', '1e400', '9223372036854775807', '9223372036854775808',
     '18446744073709551616', '9' * 5000, '0x10', '1_000', ' 3 ', '', '\n', '\x00', '--', 'standard', 'sj',
     'unknown', str(checks.MAX_STEPS), str(checks.MAX_STEPS + 1), 'x' * 3000]))
SIM_FLAGS = st.sampled_from(['--scenario', '--case', '--algorithm', '--runs', '--steps', '--warmup', '--seed',
                             '--bag', '--json', '--nope', '-h'])


@example(pairs=[('--warmup', '1000000')])     # issue 24: accepted, then minutes without a word
@example(pairs=[('--scenario', '0')])          # nightly: judged by wall time at nice 19, a starved refusal "hung"
@example(pairs=[('--runs', '7')])              # nightly: 7 runs of 1000 steps got under 5 s of CPU in 300 s of wall
@given(st.lists(st.tuples(SIM_FLAGS, HOSTILE), max_size=4))
def test_fuzzed_sim_arguments_exit_0_or_2_with_one_line(tmp_path_factory, pairs):
    """Exit 0 or 2 with one line; a run still going after JUDGED_AFTER s of CPU must have said how far it is.

    Every limit (steps, warm-up, runs) allows runs of hours, as a user may
    ask for them; what the command promises then is that it is never silent
    for longer than its heartbeat (here HEARTBEAT s, 10 s as shipped).
    """
    argv = ['sim']
    for flag, value in pairs:
        argv += [flag] if flag in ('--json', '-h') else [flag, value]
    if '-h' not in argv:
        # a run that parses must stay small: a short run of a cheap algorithm, bags in a scratch folder
        argv += ['--steps', '3', '--warmup', '2', '--runs', '1', '--algorithm', 'random'] if not (
            {'--steps', '--runs', '--warmup', '--algorithm'} & set(argv)) else []
    cwd, shipped = os.getcwd(), progress.HEARTBEAT
    os.chdir(tmp_path_factory.mktemp('cwd'))   # a fuzzed --bag or --scenario is a path relative to here
    progress.HEARTBEAT = HEARTBEAT
    try:
        code, _, err = run_cli(argv, seconds=JUDGED_AFTER, judged=True)
    finally:
        os.chdir(cwd)
        progress.HEARTBEAT = shipped
    if code is None:
        lines = err.strip().splitlines()
        assert 'Traceback' not in err and lines and all(PROGRESS_LINE.match(line) for line in lines), err
        assert len(lines) >= 2, f'{len(lines)} progress line(s) in {JUDGED_AFTER} s of CPU: {err}'
        return
    assert_clean_exit(code, err, 'sim')


PARSE_ONLY = {
    'launch': ['--agent-timeout', '--steps', '--seed', '--runs', '--bag', '--warmup', '--foxglove', '--foxglove-host'],
    'experiments': ['--runs', '--steps', '--warmup', '--seed', '--jobs', '--set', '--configs', '--scheduler'],
    'bandwidth': ['--runs', '--steps', '--seed', '--rates', '--sources', '--sensors', '--jobs', '--agent-timeout'],
    'ceiling': ['--runs', '--steps', '--spacing', '--cases', '--seed'],
    'replay': ['--rate', '--delay', '--fast', '--foxglove', '--foxglove-host'],
}


@given(st.sampled_from(sorted(PARSE_ONLY)).flatmap(
    lambda c: st.tuples(st.just(c), st.lists(st.tuples(st.sampled_from(PARSE_ONLY[c]), HOSTILE), max_size=4))))
def test_fuzzed_arguments_of_the_other_commands_parse_or_exit_2(command_pairs):
    """Parsing only: these commands would start DDS graphs or long grids, which their own tests cover."""
    command, pairs = command_pairs
    argv = [command] + (['bag.mcap'] if command == 'replay' else [])
    for flag, value in pairs:
        argv += [flag] if flag == '--fast' else [flag, value]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            cli.build_parser().parse_known_args(argv)
            code = 0
        except SystemExit as exc:
            code = exc.code
    assert_clean_exit(code, err.getvalue(), command)


@pytest.mark.parametrize('args, expected', [
    (['sim', '--seed', '-1'], '--seed: must be a non-negative whole number'),
    (['sim', '--seed', str(2 ** 63)], f'--seed: must be at most {2 ** 63 - 1}'),
    (['launch', '--seed', str(2 ** 63)], f'--seed: must be at most {2 ** 63 - 1}'),
    (['sim', '--steps', str(checks.MAX_STEPS + 1)], f'--steps: must be at most {checks.MAX_STEPS}'),
    (['sim', '--steps', '999999', '--scenario', 'sensors7'], 'more than a run may keep: at most'),
    (['launch', '--steps', '999999', '--scenario', 'sensors7'], 'more than a run may keep: at most'),
    (['sim', '--steps', '9' * 5000], "--steps: must be a positive whole number, got '99999"),
    (['launch', '--agent-timeout', '0'], '--agent-timeout: must be a positive finite number'),
    (['launch', '--agent-timeout', 'nan'], '--agent-timeout: must be a positive finite number'),
    (['launch', '--agent-timeout', 'inf'], '--agent-timeout: must be a positive finite number'),
    (['launch', '--agent-timeout', '-2'], '--agent-timeout: must be a positive finite number'),
    (['bandwidth', '--agent-timeout', 'nan'], '--agent-timeout: must be a positive finite number'),
    (['sim', '--steps', '2', '--warmup', '0', '--algorithm', 'stationary'], 'had a target in the area'),
    (['sim', '--steps', '2', '--bag', '/proc/no/such/dir/run.mcap'], '--bag /proc/no/such/dir/run.mcap: cannot write'),
    (['launch', '--bag', '/proc/no/such/dir/run.mcap'], '--bag /proc/no/such/dir/run.mcap: cannot write'),
])
def test_each_cli_limit_is_one_line_and_exit_2_in_a_real_process(args, expected, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          cwd=tmp_path, **CPU_BOUNDED)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert expected in lines[0], lines[0]


def test_a_bag_path_that_is_a_directory_or_under_a_file_is_refused_before_the_run(tmp_path):
    (tmp_path / 'file').write_text('')
    for target in (tmp_path, tmp_path / 'file' / 'run.mcap'):
        code, _, err = run_cli(['sim', '--steps', '2', '--bag', str(target)])
        assert code == 2 and f'--bag {target}: cannot write' in err, err
        assert_clean_exit(code, err, 'sim')


# --- raw CDR bytes for every decoder ------------------------------------------------------

def _cloud(n, seed, kinds=(0, 1, 2, 3)):
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=ROW_DTYPE)
    rows['kind'] = rng.choice(kinds, n)
    rows['id'] = rng.integers(-5, 10, n)
    for f in ('x', 'y', 'vx', 'vy'):
        rows[f] = rng.normal(size=n) * 100
    return cdr.encode_cloud(rows, 0, 100_000_000)


VALID = {
    'targets': convert.targets_cloud(3, np.array([[1, 2.0, 3.0, 0.5, 0.5], [4, 5.0, 6.0, 0.0, 1.0]])),
    'observation': convert.observation_cloud(2, 1, np.array([1.0, 2.0]), np.ones((2, 5)), [0, 2]),
    'peer': convert.peer_cloud(PeerMessage(sensor_id=1, step=4, position=(1.0, 2.0), targets=np.ones((2, 5)),
                                           plan=np.ones((1, 2)))),
    'command': convert.command_msg(5, 1, (0.5, -0.25)),
    'histogram': serialize_message(convert.histogram_msg(3, [1, 2, 0])),
    'event': serialize_message(convert.event_msg('end', steps=3, dead=[1])),
    'obstacles': serialize_message(convert.obstacles_marker(np.array([[1.0, 2.0, 3.0, 4.0]]))),
    'mixed cloud': _cloud(4, 1),
    'step record': convert.step_record(
        Snapshot(6, np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[1, 2.0, 3.0, 0.5, 0.5], [4, 5.0, 6.0, 0.0, 1.0]]),
                 np.array([[True, False], [True, True]])), {1: np.array([0.5, -0.25])}, (0, 1)),
}
_AS_MESSAGE = {'histogram': UInt32MultiArray, 'event': String, 'obstacles': Marker}


def decode(name, data):
    """Bytes through the decoder `name`, as its callers call it (the message types via rclpy first)."""
    if name in _AS_MESSAGE:
        try:
            msg = deserialize_message(data, _AS_MESSAGE[name])
        except Exception:  # rclpy's deserializer raises several types; report.py and the nodes drop those
            return None
        return getattr(convert, f'decode_{name}')(msg)
    if name == 'cloud object':
        try:
            msg = cdr.slow_cloud(data)
        except ValueError:  # cdr's contract: cloud_rows turns it into a MessageError
            return None
        return convert.cloud_to_rows(msg)
    return {'targets': convert.decode_targets, 'observation': convert.decode_observation, 'peer': convert.decode_peer,
            'command': convert.decode_command, 'mixed cloud': convert.cloud_rows,
            'step record': lambda data: convert.decode_step_record(data, 2)}[name](data)


DECODERS = sorted(set(VALID) | {'cloud object'}) + ['mixed cloud']


@st.composite
def mutated(draw, base):
    """A valid encoding with some bytes replaced, inserted or cut, or a header's length fields made huge."""
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(['byte', 'u32', 'cut', 'insert', 'f64']))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == 'byte' and data:
            data[at] = draw(st.integers(0, 255))
        elif kind == 'u32':
            data[at:at + 4] = struct.pack('<I', draw(st.sampled_from([0, 1, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 1])))
        elif kind == 'f64':
            data[at:at + 8] = struct.pack('<d', draw(st.sampled_from([float('nan'), float('inf'), -1e308, 2.0 ** 62])))
        elif kind == 'cut':
            del data[at:]
        else:
            data[at:at] = draw(st.binary(max_size=64))
    return bytes(data)


@given(st.sampled_from(DECODERS).flatmap(lambda name: st.tuples(st.just(name), st.one_of(
    st.binary(max_size=400), mutated(VALID.get(name, VALID['observation']))))))
def test_every_decoder_refuses_any_bytes_with_a_message_error(name_data):
    name, data = name_data
    with time_limit(5):
        try:
            decode(name, data)
        except convert.MessageError as exc:
            one_line_error(str(exc))


@given(st.integers(0, 30), st.integers(0, 2 ** 32 - 1),
       st.sampled_from(['targets', 'observation', 'peer', 'mixed cloud', 'step record']))
def test_fast_path_rows_of_any_kind_and_numbers_are_refused_or_decoded(n, seed, name):
    rng = np.random.default_rng(seed)
    rows = np.frombuffer(rng.bytes(n * ROW_DTYPE.itemsize), dtype=ROW_DTYPE)
    stamp = rng.choice([(0, 100_000_000), (-1, 0), (2 ** 31 - 1, 900_000_000), (5, 123)])
    try:
        decode(name, cdr.encode_cloud(rows, int(stamp[0]), int(stamp[1])))
    except convert.MessageError as exc:
        one_line_error(str(exc))


@given(st.one_of(st.binary(max_size=400), mutated(VALID['peer'])), st.integers(0, 8), st.integers(0, 2 ** 32 - 1))
def test_the_evaluators_peer_check_refuses_what_the_agents_decoder_refuses(data, n, seed):
    """`peer_sender` (the evaluator: step and sender only) and `decode_peer` (the agents) accept the same bytes."""
    rows = np.frombuffer(np.random.default_rng(seed).bytes(n * ROW_DTYPE.itemsize), dtype=ROW_DTYPE)
    for candidate in (data, cdr.encode_cloud(rows, 0, 100_000_000)):
        outcomes = []
        for check in (convert.peer_sender, convert.decode_peer):
            try:
                outcomes.append(check(candidate))
            except convert.MessageError:
                outcomes.append(None)
        sender, message = outcomes
        assert (sender is None) == (message is None)
        if message is not None:
            assert sender == (message.step, message.sensor_id)


@given(st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)),
       st.sampled_from(['', '[' * 100_000, '{"event": "x", "dead": ' + '[' * 5000, '1' * 5000]))
def test_event_json_of_any_shape_is_an_event_or_a_message_error(value, prefix):
    for text in (json.dumps(value), prefix, json.dumps({'event': 'end', 'dead': value, 'sensor': value})):
        try:
            convert.decode_event(String(data=text))
        except convert.MessageError as exc:
            one_line_error(str(exc))


# --- corrupted bags for mtd report and mtd replay -----------------------------------------

@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('fuzzbag') / 'run.mcap'
    code, _, err = run_cli(['sim', '--algorithm', 'sj', '--case', 'unknown', '--steps', '12', '--warmup', '20',
                            '--seed', '2', '--bag', str(path), '--json'])
    assert code == 0, err
    return path.read_bytes()


@st.composite
def corrupted(draw, data):
    data = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(['cut', 'flip', 'zero', 'random', 'u64']))
        at = draw(st.integers(0, len(data) - 1))
        if kind == 'cut':
            del data[at:]
        elif kind == 'flip' and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == 'zero':
            data[at:at + draw(st.integers(1, 64))] = bytes(min(64, len(data) - at))
        elif kind == 'random':
            data[at:at + 16] = draw(st.binary(min_size=16, max_size=16))
        else:
            data[at:at + 8] = struct.pack('<Q', draw(st.sampled_from([0, 2 ** 63, 2 ** 64 - 1, 10 ** 12])))
        if not data:
            break
    return bytes(data)


def corrupted_bags(small_bag):
    return st.one_of(corrupted(small_bag), st.binary(max_size=300).map(lambda b: small_bag[:8] + b))


@hsettings(max_examples=max(10, EXAMPLES // 3))
@given(data=st.data())
def test_mtd_report_on_a_corrupted_bag_reports_or_says_one_line(small_bag, tmp_path_factory, data):
    path = tmp_path_factory.mktemp('bad') / 'bad.mcap'
    path.write_bytes(data.draw(corrupted_bags(small_bag)))
    code, out, err = run_cli(['report', str(path), '--json', '--out', str(path.parent / 'out'), '--html'], seconds=60)
    assert 'Traceback' not in err, err
    assert code in (0, 1, 2), (code, err)
    if code == 2:
        assert_clean_exit(code, err, 'report')
    elif code == 1:
        assert all(line.startswith('mtd report: ') for line in err.strip().splitlines()), err
    else:
        json.loads(out)
    if code != 2:
        assert (path.parent / 'out' / 'report.html').stat().st_size > 0


class _WouldPublish(Exception):
    """Raised instead of rclpy.init: the bag was read, the replay would start publishing now."""


@hsettings(max_examples=max(10, EXAMPLES // 2))
@given(data=st.data())
def test_mtd_replay_reads_a_corrupted_bag_or_says_one_line(small_bag, tmp_path_factory, monkeypatch, data):
    """In-process up to the first publisher: everything replay reads from the bag, without DDS."""
    def stop(*args, **kwargs):
        raise _WouldPublish
    monkeypatch.setattr(replay.rclpy, 'init', stop)
    monkeypatch.setattr(replay.signal, 'signal', lambda *args: None)
    path = tmp_path_factory.mktemp('bad') / 'bad.mcap'
    path.write_bytes(data.draw(corrupted_bags(small_bag)))
    try:
        code, _, err = run_cli(['replay', str(path), '--fast', '--delay', '0'], seconds=60)
    except _WouldPublish:
        rec = replay.load(path)
        assert rec.messages and all(m.topic in rec.types and m.topic in rec.qos for m in rec.messages)
        return
    assert_clean_exit(code, err, 'replay')
    assert code == 2


def test_mtd_replay_in_a_real_process_on_corrupted_bags(small_bag, tmp_path):
    """A few corruptions end to end, over DDS in a domain of their own (localhost only)."""
    env = dict(os.environ, ROS_DOMAIN_ID='173', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    rng = np.random.default_rng(9)
    cases = [small_bag[:len(small_bag) // 2], small_bag[:200]]
    for at in rng.integers(100, len(small_bag) - 100, 2):
        broken = bytearray(small_bag)
        broken[at:at + 8] = bytes(8)
        cases.append(bytes(broken))
    codes = []
    for i, content in enumerate(cases):
        path = tmp_path / f'bad{i}.mcap'
        path.write_bytes(content)
        proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(path), '--fast', '--delay', '0'],
                              capture_output=True, text=True, env=env, **CPU_BOUNDED)
        assert proc.returncode in (0, 2) and 'Traceback' not in proc.stderr, proc.stderr
        if proc.returncode == 2:
            assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        codes.append(proc.returncode)
    assert 2 in codes


def test_replay_refuses_a_bag_whose_log_times_leave_the_run(small_bag, tmp_path, monkeypatch):
    """A forged log time far in the future would make the paced replay sleep for years."""
    src = tmp_path / 'src.mcap'
    src.write_bytes(small_bag)
    forged = tmp_path / 'forged.mcap'
    messages = list(bag.read_bag(src, raw=True))
    with bag.BagWriter(forged, metadata={'mtd': bag.read_metadata(src)['mtd']}) as writer:
        from mtd_interfaces import topics
        for topic, msg_type, profile in topics.graph(5):
            writer.add_topic(topic, msg_type, profile)
        for i, m in enumerate(messages):
            writer.write_serialized(m.topic, m.msg, m.log_time_ns + (10 ** 18 if i == len(messages) // 2 else 0))
    code, _, err = run_cli(['replay', str(forged), '--delay', '0'])
    assert code == 2 and 'log time' in err, err
    assert_clean_exit(code, err, 'replay')


def test_a_cloud_decodes_in_the_fast_path_and_the_slow_one_alike():
    data = VALID['mixed cloud']
    slow = convert.cloud_to_rows(deserialize_message(data, PointCloud2))
    fast = convert.cloud_rows(data)
    assert slow[0] == fast[0] and slow[1].tobytes() == fast[1].tobytes()


def test_a_step_record_decodes_to_what_was_encoded():
    snapshot, commands, live = convert.decode_step_record(VALID['step record'], 2)
    assert snapshot.step == 6 and snapshot.seen.tolist() == [[True, False], [True, True]]
    assert snapshot.sensors.tolist() == [[1.0, 2.0], [3.0, 4.0]] and snapshot.targets[:, 0].tolist() == [1, 4]
    assert {i: c.tolist() for i, c in commands.items()} == {1: [0.5, -0.25]} and live == (0, 1)
