"""The documentation says what the code does: the topic table, the sub-commands, the model page."""

import re
from pathlib import Path

from mtd_bringup.cli import build_parser
from mtd_interfaces import topics

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / 'README.md').read_text()


def test_readme_topic_table_lists_every_topic_with_its_type_and_publisher():
    rows = {m.group(1): m.group(0) for m in re.finditer(r'^\| `([^`]+)` \|.*$', README, re.M)}
    for topic, msg_type, qos, publisher, subscribers, _ in topics.TABLE:
        assert topic in rows, topic
        cells = [c.strip() for c in rows[topic].strip('|').split('|')]
        assert cells[1] == f'`{msg_type}`', topic
        assert cells[3] == publisher and cells[4] == subscribers, topic
        durability = topics.PROFILES[qos].durability.name.lower().replace('_', ' ')
        assert durability in cells[2], topic


def test_every_sub_command_the_readme_shows_exists():
    parser = build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    blocks = '\n'.join(re.findall(r'```bash\n(.*?)```', README, re.S))
    shown = set(re.findall(r'^mtd ([\w-]+)', blocks, re.M))
    assert shown and shown <= commands, shown - commands


def test_the_model_page_covers_the_choices_the_paper_leaves_open():
    model = (ROOT / 'docs' / 'model.md').read_text()
    for topic in ('Sensor speed', 'Target speed', 'Field of view', 'Target at an obstacle', 'Warm-up',
                  'Sensor start layout', 'A step with no target in the area'):
        assert topic in model, topic
