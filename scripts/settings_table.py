"""Write what is made from the table of settings (:mod:`fayet_ros.pipeline.settings_table`):
``config/fayet_node.yaml`` (every node parameter at its default, with its description) and the
table of settings in README.md (between its two ``settings table`` marks). Run it after a
change to the table; ``test/test_settings_table.py`` fails while they differ.

Usage: python scripts/settings_table.py [--check]   (--check: exit 1 if a file would change)
"""

from __future__ import annotations

from pathlib import Path
import sys
import textwrap
from typing import Any

from fayet_ros.pipeline.parameters import PARAMETERS
from fayet_ros.pipeline.settings_table import SETTINGS, Setting

REPO = Path(__file__).resolve().parents[1]
YAML = REPO / 'config' / 'fayet_node.yaml'
README = REPO / 'README.md'
BEGIN = '<!-- settings table: written by scripts/settings_table.py -->'
END = '<!-- end of the settings table -->'
HEAD = """\
# fayet_node parameters: every one, at its default (ros2 run fayet_ros fayet_node
# --ros-args --params-file config/fayet_node.yaml). Numbers may be written as integers
# where a float is expected (window: 2). Written by scripts/settings_table.py.
/**/fayet_node:
  ros__parameters:
"""


def _yaml(value: object) -> str:
    if isinstance(value, str):
        return f"'{value}'"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return '[' + ', '.join(repr(float(x)) for x in value) + ']'
    return repr(value)


def node_yaml() -> str:
    """config/fayet_node.yaml."""
    lines = [HEAD.rstrip('\n')]
    for name, (default, param) in PARAMETERS.items():
        text = param.description + (f' [{param.constraints}]' if param.constraints else '')
        lines += ['    # ' + line for line in textwrap.wrap(text, 90)]
        lines.append(f'    {name}: {_yaml(default)}')
    return '\n'.join(lines) + '\n'


def _default(s: Setting) -> str:
    value: Any = s.default
    if value is None:
        return '—'
    if value is False:
        return 'off'
    if isinstance(value, list):
        return 'six zeros' if not any(value) and len(value) == 6 else f'`{value}`'
    if value == '':
        return "''"
    if isinstance(value, str):
        return f'`{value}`'
    return str(value) if isinstance(value, int) else f'{value:g}'


def _range(s: Setting) -> str:
    if s.int_range is not None:
        return f'{s.int_range[0]:,}–{s.int_range[1]:,}'
    if s.float_range is not None:
        return f'{s.float_range[0]:g}–{s.float_range[1]:g}'
    return ''


def readme_table() -> str:
    """The README's table of settings, its marks included."""
    rows = [
        BEGIN,
        '| parameter | option | type | default | range | |',
        '|---|---|---|---|---|---|',
    ]
    for s in SETTINGS:
        parameter = f'`{s.name}`' if s.scope != 'offline' else '—'
        option = f'`{s.option.flag}`' if s.option is not None else '—'
        rows.append(
            f'| {parameter} | {option} | {s.type} | {_default(s)} | {_range(s)} | {s.summary} |'
        )
    return '\n'.join([*rows, END])


def readme(text: str) -> str:
    """README.md with its table of settings written from the table."""
    start, end = text.index(BEGIN), text.index(END) + len(END)
    return text[:start] + readme_table() + text[end:]


def main(argv: list[str]) -> int:
    check = '--check' in argv[1:]
    changed = []
    for path, text in ((YAML, node_yaml()), (README, readme(README.read_text()))):
        if path.read_text() != text:
            changed.append(path.name)
            if not check:
                path.write_text(text)
    if check and changed:
        print(f'error: {", ".join(changed)} differ from the table of settings', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
