"""The layer rule, read from the source with `ast`: core, then interfaces, then nodes, then the command line.

Every `import` and `from ... import` of every file under src/ counts, those
inside functions too: an import moved into a function to dodge a circle is
still the circle. A negative control builds a small tree with an upward
import and a circle and checks that the same reading finds both.
"""

import ast
import graphlib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'
PACKAGES = ('mtd_core', 'mtd_interfaces', 'mtd_world', 'mtd_sensor_agent', 'mtd_evaluator', 'mtd_bringup')
NODES = ('mtd_world', 'mtd_sensor_agent', 'mtd_evaluator')
#: The packages each package may import besides itself; the node packages may not import mtd_bringup.
ALLOWED = {'mtd_core': set(), 'mtd_interfaces': {'mtd_core'},
           **{node: {'mtd_core', 'mtd_interfaces', *NODES} - {node} for node in NODES},
           'mtd_bringup': set(PACKAGES) - {'mtd_bringup'}}


def module_files(src):
    """{module name: file} of every Python package module under src/<package>/<package>/."""
    out = {}
    for path in sorted(src.glob('*/*/**/*.py')):
        parts = path.relative_to(src).parts[1:]
        if parts[0] not in PACKAGES:
            continue
        name = '.'.join(parts)[:-len('.py')]
        out[name.removesuffix('.__init__')] = path
    return out


def imported(path, module, is_package):
    """The absolute names of everything `path` (module `module`) imports, `from X import name` as X.name."""
    package = module if is_package else module.rpartition('.')[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = '.'.join(anchor + ([base] if base else []))
            out.add(base)
            out.update(f'{base}.{alias.name}' for alias in node.names)
    return out


def import_graph(src):
    """{module: the mtd modules it imports}: a name that is no module (`from pkg import function`) counts as `pkg`,
    and a module's own parent packages not at all."""
    files = module_files(src)
    graph = {}
    for module, path in files.items():
        targets = set()
        for name in imported(path, module, path.name == '__init__.py'):
            while name and name not in files:
                name = name.rpartition('.')[0]
            # A module's own parent packages are imported before it runs: `from . import sibling` names
            # the parent, but only the sibling is a new edge.
            if name and name != module and not module.startswith(name + '.'):
                targets.add(name)
        graph[module] = targets
    return graph


def every_file_import(src):
    """(file, its ROS package, the top-level package of each import) of every .py file under src/, scripts included."""
    for path in sorted(src.rglob('*.py')):
        package = path.relative_to(src).parts[0]
        tops = {name.split('.')[0] for name in imported(path, package, True) if name}
        yield path, package, tops


def circle(src):
    try:
        graphlib.TopologicalSorter(import_graph(src)).prepare()
    except graphlib.CycleError as exc:
        return exc.args[1]
    return None


def upward_imports(src):
    """(file, package it imports against the layer rule) of every file under src/, launch files and setup.py too."""
    return [(path.relative_to(src).as_posix(), top) for path, package, tops in every_file_import(src)
            for top in sorted(tops) if top in PACKAGES and top != package and top not in ALLOWED[package]]


def rclpy_in_core(src):
    return [path.relative_to(src).as_posix() for path, package, tops in every_file_import(src)
            if package == 'mtd_core' and tops & {'rclpy', 'rosidl_runtime_py', 'launch', 'launch_ros'}]


def test_no_import_circle_under_src():
    graph = import_graph(SRC)
    assert len(graph) > 50 and graph['mtd_bringup.experiments'] >= {'mtd_bringup.errors', 'mtd_core.engine'}
    assert circle(SRC) is None, f'import circle, each imported by the next: {" <- ".join(circle(SRC))}'


def test_every_import_goes_down_the_layers():
    assert upward_imports(SRC) == []
    assert rclpy_in_core(SRC) == []


def write(root, relative, text=''):
    path = root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


@pytest.mark.parametrize('importer, line, found', [
    ('mtd_core/mtd_core/world.py', 'from mtd_interfaces import topics', ('mtd_core/mtd_core/world.py', 'mtd_interfaces')),
    ('mtd_interfaces/mtd_interfaces/topics.py', 'import mtd_world.world_node',
     ('mtd_interfaces/mtd_interfaces/topics.py', 'mtd_world')),
    ('mtd_world/mtd_world/world_node.py', 'def f():\n    from mtd_bringup.cli import main',
     ('mtd_world/mtd_world/world_node.py', 'mtd_bringup')),
])
def test_the_reading_finds_an_upward_import(tmp_path, importer, line, found):
    """Negative control: one upward import in an otherwise clean tree is found, inside a function too."""
    for package in PACKAGES:
        write(tmp_path, f'{package}/{package}/__init__.py')
    write(tmp_path, 'mtd_core/mtd_core/world.py', 'import numpy\n')
    write(tmp_path, 'mtd_interfaces/mtd_interfaces/topics.py', 'from mtd_core import world\n')
    write(tmp_path, 'mtd_world/mtd_world/world_node.py', 'from mtd_interfaces import topics\n')
    write(tmp_path, 'mtd_bringup/mtd_bringup/cli.py', 'from mtd_world import world_node\n')
    assert upward_imports(tmp_path) == []
    write(tmp_path, importer, (tmp_path / importer).read_text() + line + '\n')
    assert upward_imports(tmp_path) == [found]


def test_the_reading_finds_a_circle_through_relative_and_function_imports(tmp_path):
    """Negative control: the circle the command line once had (experiments -> cli -> experiments)."""
    write(tmp_path, 'mtd_bringup/mtd_bringup/__init__.py')
    write(tmp_path, 'mtd_bringup/mtd_bringup/errors.py')
    write(tmp_path, 'mtd_bringup/mtd_bringup/cli.py', 'def build():\n    from . import experiments\n')
    write(tmp_path, 'mtd_bringup/mtd_bringup/experiments.py', 'from .errors import UsageError\n')
    assert circle(tmp_path) is None
    write(tmp_path, 'mtd_bringup/mtd_bringup/experiments.py', 'from .errors import UsageError\nfrom .cli import build\n')
    assert set(circle(tmp_path)) == {'mtd_bringup.cli', 'mtd_bringup.experiments'}
