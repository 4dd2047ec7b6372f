"""flake8 over this package through ament_flake8, with the project settings of setup.cfg."""
from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

PKG = Path(__file__).resolve().parents[1]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=['--config', str(PKG / 'setup.cfg'), str(PKG)])
    assert rc == 0, f'{len(errors)} flake8 finding(s):\n' + '\n'.join(errors)
