"""The YAML of rosbag2's metadata.yaml (and of the QoS profiles in its .db3 files) read
without a YAML library (PyYAML's import is ~25 ms, ruamel.yaml's more): a strict subset, read
as YAML 1.2's core schema reads it (what rosbags' ruamel.yaml does), and :class:`Doubt` for
anything outside it, never another reading.

The subset: block mappings and sequences (a sequence may sit at its key's column), one entry a
line, indentation by spaces, keys of letters, digits and ``_``, scalars on one line: plain
(``~``, ``null``, ``true``/``false`` in YAML 1.2's spellings, decimal integers without a
leading zero, strings that no YAML version reads as anything else), single-quoted (``''`` for
a quote), double-quoted without escapes, ``[]`` and ``{}``. A tab, a comment, a document
marker, a flow collection with content, an anchor, tag, block scalar, multi-line scalar,
duplicate or merge key, or a plain scalar that YAML 1.1 reads as a number, a boolean or a
date (``012``, ``1_000``, ``1.5``, ``yes``, ``2024-01-01`` ...) is a doubt.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = ['Doubt', 'load']


class Doubt(Exception):
    """The text is outside the subset read here: a YAML library must read it."""


_NULL = re.compile(r'(?:~|null|Null|NULL|)\Z')
_BOOL = {'true': True, 'True': True, 'TRUE': True, 'false': False, 'False': False, 'FALSE': False}
_INT = re.compile(r'(?:0|[1-9][0-9]*)\Z')
_NUMBERISH = re.compile(r'[-+.0-9]')
_BOOL11 = re.compile(r'(?:y|Y|yes|Yes|YES|n|N|no|No|NO|on|On|ON|off|Off|OFF)\Z')


_KEY = re.compile(r'([A-Za-z0-9_]+):(?: (.*))?\Z')
_PLAIN_BAD = re.compile(r'^[\[\]{}&*!|>%@`"\',#?:-]|: | #|:\Z|\t')


def _scalar(text: str) -> Any:
    """One scalar as YAML 1.2's core schema reads it, or Doubt."""
    text = text.strip(' ')
    if text == '[]':
        return []
    if text == '{}':
        return {}
    if len(text) >= 2 and text[0] == text[-1] == "'":
        inner = text[1:-1]
        if "'" in inner.replace("''", ''):
            raise Doubt(f'scalar {text!r}')
        return inner.replace("''", "'")
    if len(text) >= 2 and text[0] == text[-1] == '"':
        inner = text[1:-1]
        if '"' in inner or '\\' in inner:
            raise Doubt(f'scalar {text!r}')
        return inner
    if text and (_PLAIN_BAD.search(text) or text.startswith('- ')):
        raise Doubt(f'scalar {text!r}')
    if _NULL.match(text):
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        return int(text)
    if _NUMBERISH.match(text) or _BOOL11.match(text):
        raise Doubt(f'scalar {text!r}')
    return text


def _lines(text: str) -> list[tuple[int, str]]:
    """(indentation, text) of the lines that are not blank."""
    out = []
    for line in text.split('\n'):
        body = line.rstrip(' \r')
        if not body.strip(' '):
            continue
        if not body.isprintable() or '#' in body or body.startswith(('---', '...', '%')):
            raise Doubt('a tab or other control character, a comment or a document marker')
        indent = len(body) - len(body.lstrip(' '))
        out.append((indent, body[indent:]))
    return out


class _Reader:
    """The lines of a document (indentation, text), read top-down."""

    def __init__(self, text: str) -> None:
        self.lines = _lines(text)
        self.i = 0

    def node(self, indent: int) -> Any:
        """The block node whose lines start at column indent."""
        col, body = self.lines[self.i]
        if col != indent:
            raise Doubt('indentation')
        if body == '-' or body.startswith('- '):
            return self.sequence(indent)
        return self.mapping(indent, None)

    def sequence(self, indent: int) -> list[Any]:
        items: list[Any] = []
        while self.i < len(self.lines):
            col, body = self.lines[self.i]
            if col < indent or (col == indent and not body.startswith('- ')):
                break  # the sequence ends; the caller judges the line
            if col > indent:
                raise Doubt('sequence')
            content = body[2:]
            if content.startswith(' ') or not content:
                raise Doubt('sequence item')
            if _KEY.match(content):  # a mapping that starts on the dash's line
                items.append(self.mapping(indent + 2, content))
            else:
                self.i += 1
                items.append(_scalar(content))
        return items

    def mapping(self, indent: int, first: str | None) -> dict[str, Any]:
        out: dict[str, Any] = {}
        while self.i < len(self.lines):
            if first is not None:
                body, first = first, None
            else:
                col, body = self.lines[self.i]
                if col < indent:
                    break
                if col > indent:
                    raise Doubt('indentation')
            m = _KEY.match(body)
            if m is None:
                raise Doubt(f'line {body!r}')
            key, value = m.group(1), m.group(2)
            if key in out or key == '<<':
                raise Doubt(f'key {key!r}')
            self.i += 1
            if value is not None and value.strip(' '):
                out[key] = _scalar(value)
                continue
            nxt = self.lines[self.i] if self.i < len(self.lines) else None
            if nxt is not None and nxt[0] > indent:
                out[key] = self.node(nxt[0])
            elif nxt is not None and nxt[0] == indent and nxt[1].startswith('- '):
                out[key] = self.sequence(indent)  # a sequence may sit at its key's column
            else:
                out[key] = None
        return out


def load(text: str) -> Any:
    """The value of a YAML document of the subset, or Doubt."""
    r = _Reader(text)
    if not r.lines:
        return None
    if r.lines[0][0] != 0:
        raise Doubt('indentation')
    body = r.lines[0][1]
    if len(r.lines) == 1 and not _KEY.match(body) and not body.startswith('- '):
        return _scalar(body)  # a document of one scalar ([] for no QoS profiles)
    value = r.node(0)
    if r.i != len(r.lines):
        raise Doubt('trailing lines')
    return value
