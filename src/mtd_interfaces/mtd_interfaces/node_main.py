"""The one `main()` of every mtd process: spin until its nodes' run is over, then shut down cleanly.

Jazzy's rclpy (7.1) has no `with rclpy.init():` form yet (init returns
None), so this is the try / finally of ros2/demos' demo_nodes_py on Jazzy,
written once. A bad scenario, parameter or run key file, a plugin
algorithm that fails, or a `StartError`, is one line on stderr and exit
2; a node whose run went on without it (its `finished` future holds a
message) says so and exits 1.
"""

import faulthandler
import os
import signal
import sys
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

try:
    from rclpy.experimental import EventsExecutor
except ImportError:                     # an rclpy older than the backport of the EventsExecutor to Jazzy
    EventsExecutor = None

from mtd_core.algorithms import AlgorithmError
from mtd_core.scenario import ScenarioError

from .auth import RunKeyError

#: Fast repair of lost samples (fastdds_lockstep.xml says why); a user's own profile file wins.
FASTDDS_PROFILE = Path(__file__).with_name('fastdds_lockstep.xml')


class StartError(Exception):
    """A node that cannot start for a reason its user can fix (a port taken, say); one line, exit 2."""


def use_lockstep_profile(environ=os.environ):
    """Point Fast DDS (2.x reads FASTRTPS_, 3.x FASTDDS_DEFAULT_PROFILES_FILE) at mtd's profile, unless one is set."""
    if not (environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') or environ.get('FASTDDS_DEFAULT_PROFILES_FILE')):
        environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)


#: The signal on which a process of mtd's nodes writes every thread's Python stack to its stderr (its log under
#: `mtd launch`), and goes on: how the launcher asks a node that outlived its run where it is stuck.
STACK_SIGNAL = signal.SIGUSR1

#: MTD_EXECUTOR: which executor spins a process's nodes.
EXECUTORS = ('events', 'single')


def make_executor(environ=os.environ):
    """rclpy's EventsExecutor, or with MTD_EXECUTOR=single its SingleThreadedExecutor.

    The EventsExecutor (C++; `rclpy.experimental` in Jazzy's rclpy 7.1)
    dispatches from queues its events fill instead of rebuilding a wait
    set in Python on every spin, which py-spy put at a quarter to a third
    of every node's time. Measured (benchmarks/executor_speed.py, in the
    tree at d1f2381): 1.5 times the lockstep's steps/s in paired launches,
    and no launch hung (docs/benchmarks.md, One-time studies). `single` keeps the classic executor at hand, and
    is the default of an rclpy without the EventsExecutor.
    """
    choice = environ.get('MTD_EXECUTOR', 'events' if EventsExecutor is not None else 'single')
    if choice == 'single':
        return SingleThreadedExecutor()
    if choice == 'events':
        if EventsExecutor is None:
            raise StartError('MTD_EXECUTOR=events: this rclpy has no rclpy.experimental.EventsExecutor')
        return EventsExecutor()
    raise StartError(f'MTD_EXECUTOR must be one of {", ".join(EXECUTORS)}, got {choice[:40]!r}')


def run_node(node_class, name, args=None, wrap_up=None):
    """Build `node_class()`, spin it until its `finished` future is done, then `wrap_up(node)`."""
    run_nodes([node_class], name, args, wrap_up)


def run_nodes(factories, name, args=None, wrap_up=None):
    """Build a node from each factory, spin them all on one executor until every `finished` future is done.

    The composition idiom: several nodes in one process, on one executor.
    A node whose run is over leaves the graph at once, as its own process
    would by exiting (its alive beacons must stop with it); the process
    exits when the last one is done, 1 if any of them says why it stopped.
    """
    use_lockstep_profile()
    faulthandler.register(STACK_SIGNAL, all_threads=True)
    rclpy.init(args=args)
    nodes, failed = [], []
    executor = None
    try:
        executor = make_executor()
        for factory in factories:
            nodes.append(factory())
            executor.add_node(nodes[-1])
        running = list(nodes)
        while running:
            executor.spin_once(timeout_sec=0.5)
            for node in [n for n in running if n.finished.done()]:
                running.remove(node)
                executor.remove_node(node)
                if wrap_up is not None:
                    wrap_up(node)
                if isinstance(node.finished.result(), str):
                    failed.append(node)
                    label = name if len(nodes) == 1 else f'{name}: {node.get_name()}'
                    print(f'{label}: {node.finished.result()}', file=sys.stderr)
                node.destroy_node()
                nodes.remove(node)
        if failed:
            sys.exit(1)
    except (ScenarioError, RunKeyError, AlgorithmError, StartError) as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=0)
        rclpy.try_shutdown()
