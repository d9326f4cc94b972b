"""The code base meets the lint rules of pyproject.toml ([tool.ruff]): `ruff check .` is part of the tests."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _ruff():
    exe = shutil.which('ruff') or str(Path(sys.executable).with_name('ruff'))
    if not Path(exe).is_file():
        pytest.skip('ruff is not installed (pip install .[test])')
    return exe


def test_ruff_check_passes():
    r = subprocess.run([_ruff(), 'check', '--no-cache', '.'], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, f'ruff check found problems:\n{r.stdout}\n{r.stderr}'
