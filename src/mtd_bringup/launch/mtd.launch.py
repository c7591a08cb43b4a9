"""One mtd run under `ros2 launch`: the nodes `mtd launch` starts, with the same parameters.

    ros2 launch mtd_bringup mtd.launch.py algorithm:=sj case:=unknown

Each launch argument is the `mtd launch` flag of the same name (`agent_timeout:=3.0` is
`--agent-timeout 3.0`, `no_bag:=true` is `--no-bag`); one left empty takes that flag's default.
The arguments are parsed by `mtd launch`'s own parser and checked by its own checks, and the list
of processes comes from `mtd_bringup.launch.run_processes`, the function `mtd launch` starts its
processes from. What `ros2 launch` does differently: the run is `run:=R` of one launch (no
--runs), in the shell's ROS_DOMAIN_ID and discovery settings (no leased domain), and the
evaluator writes its summary to `summary:=` (default: beside the bag, .json).
"""

import shutil
import tempfile
from pathlib import Path

from mtd_bringup import launch as mtd_launch
from mtd_bringup.cli import build_parser
from mtd_bringup.errors import UsageError, one_line
from mtd_interfaces import auth

try:
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler
    from launch.event_handlers import OnShutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.parameter_descriptions import ParameterValue
except ImportError:     # no ROS 2 launch here (a pip install): `processes` still says what a launch would start
    LaunchDescription = None

#: The `mtd launch` flags a launch argument stands for, with their help; '' is the flag's default.
FLAGS = {
    'scenario': 'bundled scenario name or a YAML path',
    'case': 'known or unknown',
    'algorithm': 'the algorithm every agent runs (mtd algorithms lists them)',
    'seed': 'the seed',
    'steps': "measured steps (default: the scenario's)",
    'warmup': "warm-up steps (default: the scenario's)",
    'agent_timeout': 'seconds the world waits for an agent',
    'startup_timeout': 'seconds the world waits for the agents before the first step',
    'agents_per_process': 'K agent nodes to a process',
    'nodes': 'start only these nodes here: world, evaluator, agent:I, agent:I-J',
    'bag': 'the MCAP bag (default: a timestamped file under runs/)',
    'no_bag': 'true: record no bag',
    'run_key_file': 'the run key (default: a fresh one, in a folder removed at shutdown)',
    'foxglove': 'serve the run on Foxglove on this port',
    'foxglove_host': 'the address the Foxglove server listens on',
    'foxglove_wait': 'seconds the first step waits for a Foxglove client',
}
SWITCHES = {'no_bag'}
#: Launch arguments of the launch file alone: the run's index, and where the summary goes.
OWN = {'run': 'the run index (the seed and the run pick the run, as in mtd launch --runs)',
       'summary': "the evaluator's JSON summary (default: the bag's path with .json, or runs/)"}


def mtd_launch_args(values):
    """The `mtd launch` command line of launch-argument values {name: text}."""
    argv = ['launch']
    for name in FLAGS:
        value = values.get(name, '')
        flag = '--' + name.replace('_', '-')
        if name in SWITCHES:
            if value.lower() not in ('', 'false', 'true'):
                raise UsageError(f'{name}:={value}: true or false')
            argv += [flag] if value.lower() == 'true' else []
        elif value != '':
            argv += [flag, value]
    return argv


def processes(values, key_dir):
    """(process name, package, executable, node name, parameters) of the run that launch arguments `values` ask for.

    The key, when none is given, is a fresh one in `key_dir`.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(mtd_launch_args(values))
    except SystemExit:
        raise UsageError('a launch argument is not what mtd launch takes (its line is above)') from None
    run = values.get('run') or '0'
    if not run.isdigit():
        raise UsageError(f'run:={run}: a non-negative whole number')
    choices = mtd_launch.checked_choices(args)
    bag = mtd_launch.run_bag_path(args, choices, int(run))
    summary = Path(values.get('summary') or (bag or mtd_launch.default_bag_path(
        choices.scenario.name, args.case, args.algorithm, int(run))).with_suffix('.json'))
    if bag is not None:
        mtd_launch.prepare_bag(bag)
    summary.parent.mkdir(parents=True, exist_ok=True)
    key = args.run_key_file or auth.write_key_file(Path(key_dir) / 'run.key')
    return mtd_launch.run_processes(choices.scenario_path, args.case, args.algorithm, args.seed, int(run),
                                    choices.steps, choices.warmup, choices.scenario.n_sensors, summary, bag, key,
                                    args.agent_timeout, args.startup_timeout, args.agents_per_process, choices.nodes,
                                    choices.foxglove, choices.foxglove_wait)


def _nodes(context):
    """The run's nodes, and the removal at shutdown of the folder a fresh run key is made in."""
    values = {name: LaunchConfiguration(name).perform(context) for name in (*FLAGS, *OWN)}
    key_dir = tempfile.mkdtemp(prefix='mtd-launch-')
    cleanup = RegisterEventHandler(OnShutdown(on_shutdown=lambda event, context: shutil.rmtree(key_dir, True)))
    try:
        plan = processes(values, key_dir)
    except UsageError as exc:
        shutil.rmtree(key_dir, True)
        raise RuntimeError(f'mtd.launch.py: {one_line(exc, 1000)}') from None
    return [cleanup] + [Node(package=package, executable=exe, name=node_name, output='screen',
                             parameters=[{k: ParameterValue(v, value_type=str) if isinstance(v, str) else v
                                          for k, v in params.items()}])
                        for _, package, exe, node_name, params in plan]


def generate_launch_description():
    arguments = [DeclareLaunchArgument(name, default_value='', description=text)
                 for name, text in {**FLAGS, **OWN}.items()]
    return LaunchDescription([*arguments, OpaqueFunction(function=_nodes)])
