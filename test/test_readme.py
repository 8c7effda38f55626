"""Figures in the README that a command re-measures: they must still hold."""

from __future__ import annotations

from pathlib import Path
import re
import sys

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'scripts'))

import accuracy_table  # noqa: E402

NUMBER = re.compile(r'\d+(?:\.\d+)?(?:e[-+]?\d+)?')


def _rows(table: str) -> list[str]:
    return [line for line in table.splitlines() if line.startswith('| `')]


def _agrees(written: str, measured: str) -> bool:
    # the README rounds to its printed digits; the CPU's rounding may move the last one
    if written.isdigit():  # counts (messages rejected, missing) are exact
        return written == measured
    w, m = float(written), float(measured)
    mantissa = written.split('e')[0]
    decimals = len(mantissa.split('.')[1]) if '.' in mantissa else 0
    unit = 10.0**-decimals * (10.0 ** int(written.split('e')[1]) if 'e' in written else 1)
    return abs(w - m) <= max(0.05 * abs(m), unit)


def test_measured_accuracy_table_holds():
    readme = (ROOT / 'README.md').read_text()
    section = readme.split('## Measured accuracy\n', 1)[1]
    written = _rows(section.split('\n\n| wrench stamps', 1)[0])
    measured = _rows(accuracy_table.markdown(*accuracy_table.measure()))
    assert len(written) == len(measured) == 5
    for w, m in zip(written, measured, strict=True):
        assert w.split(' (')[0].split(' |')[0] == m.split(' (')[0].split(' |')[0]
        wn, mn = NUMBER.findall(w), NUMBER.findall(m)
        assert len(wn) == len(mn), (w, m)
        bad = [(a, b) for a, b in zip(wn, mn, strict=True) if not _agrees(a, b)]
        assert not bad, f'README row {w[:40]}...: (written, measured) {bad}'
