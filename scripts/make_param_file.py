"""Write config/fayet_node.yaml: every parameter of fayet_node at its default, with its
description (run after adding a parameter to fayet_ros/parameters.py; a test checks it).

Usage: python scripts/make_param_file.py [OUT]   (default: config/fayet_node.yaml)
"""

from __future__ import annotations

from pathlib import Path
import sys
import textwrap

from fayet_ros.pipeline.parameters import PARAMETERS

HEAD = """\
# fayet_node parameters: every one, at its default (ros2 run fayet_ros fayet_node
# --ros-args --params-file config/fayet_node.yaml). Numbers may be written as integers
# where a float is expected (window: 2). Written by scripts/make_param_file.py.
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


def main(argv: list[str]) -> int:
    out = Path(argv[1] if len(argv) > 1 else 'config/fayet_node.yaml')
    lines = [HEAD.rstrip('\n')]
    for name, (default, param) in PARAMETERS.items():
        text = param.description + (f' [{param.constraints}]' if param.constraints else '')
        lines += ['    # ' + line for line in textwrap.wrap(text, 90)]
        lines.append(f'    {name}: {_yaml(default)}')
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text('\n'.join(lines) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
