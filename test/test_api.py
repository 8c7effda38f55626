"""The public API: the names ``fayet_ros`` exports, its import cost, and the README's Python
example run as written."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

import fayet_ros

ROOT = Path(__file__).resolve().parent.parent


def test_every_exported_name_resolves():
    assert len(fayet_ros.__all__) >= 10
    for name in fayet_ros.__all__:
        assert getattr(fayet_ros, name) is not None, name
    assert set(fayet_ros.__all__) <= set(dir(fayet_ros))
    with pytest.raises(AttributeError, match='no attribute'):
        fayet_ros.no_such_name  # noqa: B018


def test_importing_the_package_loads_nothing_and_sets_no_threads():
    # a program that imports the library keeps its own BLAS threads; numpy is loaded on use
    env = {k: v for k, v in os.environ.items() if not k.endswith('_NUM_THREADS')}
    code = (
        'import os, sys, fayet_ros; '
        "print('numpy' in sys.modules, os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    out = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ['False', 'None']


def test_console_scripts_use_one_blas_thread():
    env = {k: v for k, v in os.environ.items() if not k.endswith('_NUM_THREADS')}
    code = (
        'import os, fayet_ros.console as c; c.single_threaded_blas(); '
        "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    )
    out = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ['1', '1']
    env['OPENBLAS_NUM_THREADS'] = '2'  # the user's choice stands
    out = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ['2', '1']


def test_readme_python_example_runs(monkeypatch):
    readme = (ROOT / 'README.md').read_text()
    section = readme.split('## From Python\n', 1)[1].split('\n## ', 1)[0]
    blocks = re.findall(r'```python\n(.*?)```', section, flags=re.S)
    assert len(blocks) == 1
    monkeypatch.chdir(ROOT)
    printed = io.StringIO()
    scope: dict[str, object] = {}
    with contextlib.redirect_stdout(printed):
        exec(compile(blocks[0], 'README.md', 'exec'), scope)  # noqa: S102
    mass = float(re.search(r'mass (\S+) ±', printed.getvalue()).group(1))
    truth = scope['res'].truth  # the bag's recorded ground truth
    assert truth is not None and abs(mass - truth.mass) < 0.01 * truth.mass
    assert "'mass': True" in printed.getvalue()
    report = scope['report']
    assert isinstance(report, dict) and report['fit']['ok'] is True


def test_all_is_what_the_type_checker_sees_imported():
    from fayet_ros._exports import type_checking_imports

    source = Path(fayet_ros.__file__).read_text(encoding='utf-8')
    assert list(type_checking_imports(source)) == fayet_ros.__all__
    assert 'Identifier' in fayet_ros.__all__ and '__version__' not in fayet_ros.__all__
