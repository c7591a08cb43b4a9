"""The documentation says what the code does: the topic table, every command shown, every link, the model page."""

import re
import shlex
import sys
from pathlib import Path

import pytest

from mtd_bringup.cli import build_parser
from mtd_interfaces import topics

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
PAGES = [README, ROOT / 'CONTRIBUTING.md', ROOT / 'docker' / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
DISTRIBUTED = (ROOT / 'docs' / 'distributed.md').read_text()
#: A command line that shows a placeholder or a choice, not one to run as it is, or names the example plugin
#: (examples/mtd-greedy, not installed here): only its sub-command is checked.
PLACEHOLDER = re.compile(r'\.\.\.|[\[\]<>$|]|\b(HOST|BAG|FILE|PATH|DIR|NAME|PORT|greedy)\b')


def shown_commands(page):
    """(line, command) of every command a ```bash block of the page shows, its comment cut off."""
    out = []
    for block in re.findall(r'```(?:bash|sh)\n(.*?)```', page.read_text(), re.S):
        for line in block.replace('\\\n', ' ').splitlines():
            command = re.split(r'\s#\s|\s{2,}#', line)[0].strip()
            if command and not command.startswith('#'):
                out.append((line, command))
    return out


def test_the_topic_table_lists_every_topic_with_its_type_and_publisher():
    rows = {m.group(1): m.group(0) for m in re.finditer(r'^\| `([^`]+)` \|.*$', DISTRIBUTED, re.M)}
    for topic, msg_type, qos, publisher, subscribers, _ in topics.TABLE:
        assert topic in rows, topic
        cells = [c.strip() for c in rows[topic].strip('|').split('|')]
        assert cells[1] == f'`{msg_type}`', topic
        assert cells[3] == publisher and cells[4] == subscribers, topic
        durability = topics.PROFILES[qos].durability.name.lower().replace('_', ' ')
        assert durability in cells[2], topic


def test_the_readme_stays_a_front_page():
    assert len(README.read_text().splitlines()) <= 200


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_mtd_command_a_page_shows_parses(page):
    parser = build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    for line, command in shown_commands(page):
        words = shlex.split(re.sub(r'^(\.venv/bin/|\$BIN/)', '', command))
        if not words or words[0] != 'mtd':
            continue
        assert len(words) > 1 and words[1] in commands, line
        if PLACEHOLDER.search(command):
            continue
        try:
            parser.parse_args(words[1:])
        except SystemExit as e:
            pytest.fail(f'{page.name}: `{command}` does not parse (exit {e.code})')


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_benchmark_a_page_runs_exists(page):
    sys.path.insert(0, str(ROOT))
    from benchmarks.__main__ import BY_NAME
    for line, command in shown_commands(page):
        for script in re.findall(r'benchmarks/(\w+\.py)', command):
            assert (ROOT / 'benchmarks' / script).is_file(), line
        named = re.search(r'-m benchmarks\s+([\w-]+)', command)
        if named and not named.group(1).startswith('-'):
            assert named.group(1) in BY_NAME, line


def slug(heading):
    """The anchor GitHub gives a heading."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_of_a_page_resolves(page):
    text = re.sub(r'```.*?```', '', page.read_text(), flags=re.S)
    for target in re.findall(r'\]\(([^)\s]+)\)', text):
        if re.match(r'[a-z]+:', target):
            continue
        path, _, anchor = target.partition('#')
        file = (page.parent / path).resolve() if path else page
        assert file.exists(), f'{page.name}: {target}'
        if anchor and file.suffix == '.md':
            headings = re.findall(r'^#+ (.*)$', file.read_text(), re.M)
            assert anchor in {slug(h) for h in headings}, f'{page.name}: {target}'


def test_the_model_page_covers_the_choices_the_paper_leaves_open():
    model = (ROOT / 'docs' / 'model.md').read_text()
    for topic in ('Sensor speed', 'Target speed', 'Field of view', 'Target at an obstacle', 'Warm-up',
                  'Sensor start layout', 'A step with no target in the area'):
        assert topic in model, topic
