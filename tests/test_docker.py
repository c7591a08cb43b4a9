"""docker/: the image and the compose file, checked without Docker.

Docker cannot run on the development machine, so these tests read the files
instead: every compose service must be a `ros2 run PKG EXE` of a console
script its setup.py declares and the colcon workspace installs (resolved
through the ament index, as `ros2 run` resolves it), with a node name and
exactly the parameters `mtd launch` gives that node, each one declared by the
node. The helper `validate_command` does the per-command checks; the
negative controls at the end show it rejects broken commands.
"""

import ast
import re
import shlex
from pathlib import Path

import pytest
import yaml

from mtd_bringup.launch import node_commands
from mtd_bringup.processes import LaunchError, resolve_executable
from mtd_core.algorithms import REGISTRY
from mtd_core.scenario import CASES, load_scenario

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / 'docker'
COMPOSE = DOCKER / 'compose.yaml'
DOCKERFILE = DOCKER / 'Dockerfile'
SRC = REPO / 'src'

#: Parameters rclpy declares on every node by itself (name: type of its value).
BUILTIN_PARAMETERS = {'use_sim_time': bool}


class CommandError(AssertionError):
    """A compose command that would not start the node it names."""


# --- reading the files ------------------------------------------------------

_VAR = re.compile(r'\$(?:\$|\{(?P<braced>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:?[-?])(?P<default>[^}]*))?\}'
                  r'|(?P<bare>[A-Za-z_][A-Za-z0-9_]*))')


def interpolate(text, env=None):
    """Compose's variable substitution: ${VAR}, ${VAR:-default}, ${VAR-default}, $VAR, $$.

    With `env` empty (the default) every variable takes its default, which
    is what `docker compose up` does on a machine that sets none of them.
    """
    env = env or {}

    def sub(m):
        if m.group(0) == '$$':
            return '$'
        name = m.group('braced') or m.group('bare')
        op, default = m.group('op'), m.group('default')
        value = env.get(name)
        if op in (':-', ':?'):
            return value if value else (default or '')
        if op in ('-', '?'):
            return value if value is not None else (default or '')
        return value or ''
    return _VAR.sub(sub, text)


def variable_defaults(text):
    """Every ${VAR:-default} of a text: {VAR: {defaults seen}}."""
    out = {}
    for m in _VAR.finditer(text):
        if m.group('braced') and m.group('op') == ':-':
            out.setdefault(m.group('braced'), set()).add(m.group('default'))
    return out


def load_compose():
    return yaml.safe_load(COMPOSE.read_text())


def command_argv(command, env=None):
    """A compose `command:` (list or string) as the argv the container runs."""
    if isinstance(command, list):
        return [interpolate(str(a), env) for a in command]
    return shlex.split(interpolate(command, env))


def console_scripts(package):
    """{executable: 'module:function'} from src/<package>/setup.py's entry_points."""
    setup_py = SRC / package / 'setup.py'
    if not setup_py.is_file():
        raise CommandError(f'no package {package} under src/ ({setup_py} is missing)')
    for node in ast.walk(ast.parse(setup_py.read_text())):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    entries = ast.literal_eval(kw.value).get('console_scripts', [])
                    out = {}
                    for entry in entries:
                        name, _, target = entry.partition('=')
                        out[name.strip()] = target.strip()
                    return out
            return {}
    raise CommandError(f'{setup_py}: no setup() call')


def module_source(package, target):
    """The source file of an entry point's module ('mtd_world.world_node:main')."""
    module = target.partition(':')[0]
    path = SRC / package / Path(*module.split('.')).with_suffix('.py')
    if not path.is_file():
        raise CommandError(f'entry point {target} of {package}: no module file {path}')
    return path


def declared_parameters(path):
    """{name: type of the default} of every self.declare_parameter('name', default) in a module."""
    out = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == 'declare_parameter' and node.args
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            default = ast.literal_eval(node.args[1]) if len(node.args) > 1 else None
            out[node.args[0].value] = type(default) if default is not None else None
    return out


def ros_value(text):
    """A `-p name:=value` value the way ROS 2 reads it (YAML)."""
    return yaml.safe_load(text) if text != '' else ''


def validate_command(argv, resolve=True, prefix_path=None):
    """Check one container command; (package, executable, node name, {param: value}) or CommandError.

    `ros2 run PKG EXE --ros-args -r __node:=NAME -p k:=v ...`, where EXE is
    a console script of PKG's setup.py, (resolve=True) the workspace installs
    it where `ros2 run` looks (the ament index of ros2_ws/install, or of
    `prefix_path`), and every k is declared by EXE's node (or is
    built into rclpy) with a value of the declared type.
    """
    if len(argv) < 4 or argv[:2] != ['ros2', 'run']:
        raise CommandError(f'not `ros2 run PKG EXE ...`: {argv[:4]}')
    package, executable, rest = argv[2], argv[3], argv[4:]
    scripts = console_scripts(package)
    if executable not in scripts:
        raise CommandError(f'{package} has no console script {executable} (it has: {sorted(scripts)})')
    if resolve:
        try:
            resolve_executable(package, executable, prefix_path=prefix_path)
        except LaunchError as exc:
            raise CommandError(f'ros2 run {package} {executable} would fail: {exc}') from None
    declared = {**declared_parameters(module_source(package, scripts[executable])), **BUILTIN_PARAMETERS}
    if not rest or rest[0] != '--ros-args':
        raise CommandError(f'{package} {executable}: arguments must start with --ros-args, got {rest[:1]}')
    node_name, params, i = None, {}, 1
    while i < len(rest):
        flag = rest[i]
        if flag not in ('-r', '-p') or i + 1 >= len(rest) or ':=' not in rest[i + 1]:
            raise CommandError(f'{package} {executable}: cannot read {rest[i:i + 2]}')
        key, _, value = rest[i + 1].partition(':=')
        if flag == '-r':
            if key != '__node':
                raise CommandError(f'{package} {executable}: unexpected remap {rest[i + 1]}')
            node_name = value
        else:
            if key not in declared:
                raise CommandError(f'{package} {executable}: parameter {key} is not declared by its node '
                                   f'(declared: {sorted(declared)})')
            if key in params:
                raise CommandError(f'{package} {executable}: parameter {key} given twice')
            params[key] = ros_value(value)
            want = declared[key]
            if want is not None and type(params[key]) is not want:
                raise CommandError(f'{package} {executable}: parameter {key}:={value} parses as '
                                   f'{type(params[key]).__name__}, the node declares {want.__name__}')
        i += 2
    if not node_name:
        raise CommandError(f'{package} {executable}: no -r __node:=NAME')
    return package, executable, node_name, params


def services():
    """{service: (package, executable, node name, params)} of the compose file with default variables."""
    return {name: validate_command(command_argv(svc['command']))
            for name, svc in load_compose()['services'].items()}


def compose_scenario():
    names = {params['scenario'] for *_, params in services().values()}
    assert len(names) == 1, f'services disagree on the scenario: {names}'
    return names.pop()


def dockerfile_instructions():
    """[(INSTRUCTION, arguments)] with continuation lines joined and comments dropped."""
    out, current = [], ''
    for line in DOCKERFILE.read_text().splitlines():
        stripped = line.strip()
        if not current and (not stripped or stripped.startswith('#')):
            continue
        if current and stripped.startswith('#'):
            continue
        if stripped.endswith('\\'):
            current += stripped[:-1] + ' '
            continue
        current += stripped
        word, _, args = current.partition(' ')
        out.append((word.upper(), ' '.join(args.split())))
        current = ''
    return out


# --- the compose file -------------------------------------------------------

def test_every_service_is_ros2_run_of_an_installed_executable_with_declared_parameters():
    svcs = load_compose()['services']
    assert svcs, 'compose.yaml has no services'
    for name, svc in svcs.items():
        try:
            validate_command(command_argv(svc['command']))
        except CommandError as exc:
            pytest.fail(f'service {name}: {exc}')


def test_services_are_the_launch_graph_with_exactly_its_node_names_and_parameters():
    scenario = load_scenario(compose_scenario())
    expected = {node: (package, exe, params) for _, package, exe, node, params in node_commands(
        'standard', 'known', 'sj', 1, 0, 0, -1, scenario.n_sensors, 'summary.json', 'bag.mcap', 5.0,
        '/run/mtd/run.key')}
    got = {}
    for service, (package, exe, node, params) in services().items():
        assert node not in got, f'two services start node {node}'
        got[node] = (service, package, exe, params)
    assert set(got) == set(expected), f'nodes differ from node_commands: {set(got) ^ set(expected)}'
    for node, (package, exe, params) in expected.items():
        service, got_package, got_exe, got_params = got[node]
        assert (got_package, got_exe) == (package, exe), f'{service}: starts {got_package} {got_exe}'
        assert set(got_params) == set(params), (
            f'{service}: parameters differ from node_commands: {sorted(set(got_params) ^ set(params))}')
        assert got_params['use_sim_time'] is params['use_sim_time'], f'{service}: use_sim_time'


def test_one_agent_service_per_sensor_of_the_named_scenario():
    n = load_scenario(compose_scenario()).n_sensors
    ids = [params['sensor_id'] for package, exe, node, params in services().values()
           if (package, exe) == ('mtd_sensor_agent', 'agent')]
    assert sorted(ids) == list(range(n)), f'sensor_id of the agents: {sorted(ids)}, scenario has {n} sensors'
    for package, exe, node, params in services().values():
        if package == 'mtd_sensor_agent':
            assert node == f'mtd_agent_{params["sensor_id"]}'


def test_variables_have_one_default_each_and_the_defaults_are_valid_choices():
    defaults = variable_defaults(COMPOSE.read_text())
    for var, values in defaults.items():
        assert len(values) == 1, f'{var} has several defaults: {values}'
    for var in ('MTD_SCENARIO', 'MTD_CASE', 'MTD_ALGORITHM', 'MTD_SEED', 'MTD_RUN', 'ROS_DOMAIN_ID'):
        assert var in defaults, f'{var} is not a ${{{var}:-default}} choice'
    assert defaults['MTD_ALGORITHM'] == {'sj'}
    assert defaults['MTD_ALGORITHM'] <= set(REGISTRY)
    assert defaults['MTD_CASE'] <= set(CASES)


def test_choices_reach_every_node_that_takes_them():
    env = {'MTD_ALGORITHM': 'parker', 'MTD_CASE': 'unknown', 'MTD_SEED': '7', 'MTD_RUN': '3'}
    for name, svc in load_compose()['services'].items():
        _, _, _, params = validate_command(command_argv(svc['command'], env), resolve=False)
        if 'algorithm' in params:
            assert params['algorithm'] == 'parker', name
        if 'case' in params:
            assert params['case'] == 'unknown', name
        assert (params['seed'], params['run']) == (7, 3), name


def test_services_share_the_common_block_and_dds_can_deliver_between_them():
    data = load_compose()
    assert 'x-common' in data
    svcs = data['services'].values()
    assert len({s['image'] for s in svcs}) == 1
    for svc in svcs:
        env = {k: interpolate(str(v)) for k, v in svc['environment'].items()}
        assert env['ROS_DOMAIN_ID'].isdigit()
        if svc.get('network_mode') == 'host':
            # Fast DDS sees one host and uses SHM: the containers must share /dev/shm.
            assert svc.get('ipc') == 'host', 'network_mode: host without ipc: host delivers no data'
            assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') in (None, 'LOCALHOST', 'SUBNET')
        else:
            # Separate network namespaces: discovery must reach beyond localhost.
            assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST'


def test_the_evaluator_writes_into_the_mounted_runs_volume():
    svc = load_compose()['services']['evaluator']
    mounts = {}
    for volume in svc['volumes']:
        host, _, container = volume.partition(':')
        mounts[container.split(':')[0]] = (COMPOSE.parent / host).resolve()
    _, _, _, params = services()['evaluator']
    for key in ('summary_path', 'bag_path'):
        parent = str(Path(params[key]).parent)
        assert parent in mounts, f'{key} {params[key]} is not on a mounted volume ({sorted(mounts)})'
        assert mounts[parent] == REPO / 'runs'
    assert params['bag_path'].endswith('.mcap')


# --- the image --------------------------------------------------------------

def test_dockerfile_builds_the_workspace_on_ros_jazzy():
    steps = dockerfile_instructions()
    assert steps[0][0] == 'FROM' and re.fullmatch(r'ros:jazzy(-ros-base)?', steps[0][1]), steps[0]
    copies = [args.split() for word, args in steps if word == 'COPY']
    assert any(c[-2].rstrip('/') == 'src' and c[-1].rstrip('/') == '/ws/src' for c in copies), copies
    runs = ' '.join(args for word, args in steps if word == 'RUN')
    assert 'colcon build' in runs and '--symlink-install' not in runs
    assert 'rosdep install --from-paths src --ignore-src' in runs
    for pkg in ('python3-numba', 'python3-numpy', 'python3-shapely', 'python3-yaml', 'python3-pip'):
        assert re.search(rf'apt-get install[^&]*\b{pkg}\b', runs), f'{pkg} is not apt-installed'
    workdir = [args for word, args in steps if word == 'WORKDIR']
    assert workdir and workdir[-1] == '/ws'


def test_dockerfile_pins_the_pip_only_packages_to_requirements_txt():
    steps = dockerfile_instructions()
    copies = [args.split() for word, args in steps if word == 'COPY']
    dest = next(c[-1] for c in copies if c[0] == 'requirements.txt')
    pip = next(args for word, args in steps if word == 'RUN' and 'pip install' in args)
    assert '--break-system-packages' in pip
    assert f'-c {dest}' in pip, 'pip must take requirements.txt as its constraints file'
    assert re.search(r'\bmcap\b', pip) and 'mcap-ros2-support' in pip
    pins = dict(line.split('==') for line in (REPO / 'requirements.txt').read_text().splitlines()
                if '==' in line and not line.startswith('#'))
    assert 'mcap' in pins and 'mcap-ros2-support' in pins


def test_every_python_rosdep_key_is_installed_or_skipped():
    steps = dockerfile_instructions()
    runs = ' '.join(args for word, args in steps if word == 'RUN')
    skipped = set(' '.join(re.findall(r'--skip-keys\s+"?([^"&]+)"?', runs)).split())
    apt = set(re.findall(r'\bpython3-[\w-]+', ' '.join(re.findall(r'apt-get install([^&]*)', runs))))
    for package_xml in SRC.glob('*/package.xml'):
        for key in re.findall(r'<exec_depend>(python3-[\w-]+)</exec_depend>', package_xml.read_text()):
            assert key in apt or key in skipped, f'{package_xml.parent.name}: {key} is neither apt-installed nor skipped'
    assert 'python3-mcap' in skipped


def test_entrypoint_sources_ros_and_the_workspace_then_execs():
    steps = dockerfile_instructions()
    entry = next(args for word, args in steps if word == 'ENTRYPOINT')
    target = yaml.safe_load(entry)[0]
    copied = next(c for c in (args.split() for word, args in steps if word == 'COPY') if c[-1] == target)
    script = (REPO / copied[0]).read_text()
    lines = [line.strip() for line in script.splitlines() if line.strip() and not line.startswith('#')]
    assert any(re.fullmatch(r'source "?/opt/ros/(\$\{ROS_DISTRO:-jazzy\}|jazzy)/setup\.bash"?', line) for line in lines)
    assert 'source /ws/install/setup.bash' in lines
    assert lines[-1] == 'exec "$@"'


def test_dockerignore_keeps_local_builds_out_and_what_the_image_copies_in():
    ignored = {line.strip().rstrip('/') for line in (REPO / '.dockerignore').read_text().splitlines()
               if line.strip() and not line.startswith('#')}
    assert {'.venv', 'ros2_ws/build', 'ros2_ws/install', 'ros2_ws/log', 'runs', 'out'} <= ignored
    assert not ignored & {'src', 'docker', 'requirements.txt', '*', '**'}


# --- negative controls: the helper must reject what would not run ----------

GOOD_AGENT = ('ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_0 '
              '-p scenario:=standard -p algorithm:=sj -p seed:=1 -p run:=0 -p sensor_id:=0 -p use_sim_time:=true')


def test_the_helper_accepts_a_good_command():
    assert validate_command(shlex.split(GOOD_AGENT))[2:] == (
        'mtd_agent_0', {'scenario': 'standard', 'algorithm': 'sj', 'seed': 1, 'run': 0,
                        'sensor_id': 0, 'use_sim_time': True})


@pytest.mark.parametrize('command, message', [
    (GOOD_AGENT.replace('mtd_sensor_agent agent', 'mtd_sensor_agent agnet'), 'no console script agnet'),
    (GOOD_AGENT.replace('mtd_sensor_agent agent', 'mtd_world agent'), 'no console script agent'),
    (GOOD_AGENT.replace('mtd_sensor_agent agent', 'mtd_sensors agent'), 'no package mtd_sensors'),
    (GOOD_AGENT + ' -p speed:=3.0', 'parameter speed is not declared'),
    (GOOD_AGENT + ' -p agent_timeout:=2.0', 'parameter agent_timeout is not declared'),
    (GOOD_AGENT.replace('sensor_id:=0', 'sensor_id:=0.0'), 'parameter sensor_id:=0.0 parses as float'),
    (GOOD_AGENT.replace('use_sim_time:=true', 'use_sim_time:=1'), 'parameter use_sim_time:=1 parses as int'),
    (GOOD_AGENT + ' -p seed:=2', 'parameter seed given twice'),
    (GOOD_AGENT.replace('-r __node:=mtd_agent_0 ', ''), 'no -r __node'),
    (GOOD_AGENT.replace('ros2 run', 'python3 -m'), 'not `ros2 run'),
    (GOOD_AGENT.replace(' --ros-args', ''), 'must start with --ros-args'),
])
def test_the_helper_rejects_a_wrong_command(command, message):
    with pytest.raises(CommandError, match=re.escape(message)):
        validate_command(shlex.split(command))


def test_the_helper_rejects_a_console_script_the_workspace_does_not_install(tmp_path):
    # setup.py declares `agent`, but `ros2 run` finds nothing in an ament index without the package.
    with pytest.raises(CommandError, match='would fail'):
        validate_command(shlex.split(GOOD_AGENT), prefix_path=str(tmp_path))


def test_a_made_up_compose_file_is_rejected():
    bad = yaml.safe_load('''
services:
  world:
    command: ["ros2", "run", "mtd_world", "wrld", "--ros-args", "-r", "__node:=mtd_world"]
  agent_0:
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_0
      -p sensor_id:=${SENSOR:-0} -p gain:=${GAIN:-2}
''')
    errors = {}
    for name, svc in bad['services'].items():
        with pytest.raises(CommandError) as exc:
            validate_command(command_argv(svc['command']))
        errors[name] = str(exc.value)
    assert 'no console script wrld' in errors['world']
    assert 'parameter gain is not declared' in errors['agent_0']


def test_interpolation_follows_compose():
    assert interpolate('${A:-x}-${B-y}-${C}-$$D-$E', {}) == 'x-y--$D-'
    assert interpolate('${A:-x}-${B-y}', {'A': '', 'B': ''}) == 'x-'
    assert interpolate('${A:--1}', {}) == '-1'
    assert interpolate('${A:-x}', {'A': 'z'}) == 'z'
