"""Docstring style (pydocstyle through ament_pep257), ament convention plus setup.cfg [pep257]."""
from configparser import ConfigParser
from pathlib import Path

from ament_pep257.main import main
import pytest

PKG = Path(__file__).resolve().parents[1]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    cfg = ConfigParser()
    cfg.read(PKG / 'setup.cfg')
    argv = [str(PKG)]
    for option in ('add-ignore', 'add-select'):
        argv += [f'--{option}', *cfg['pep257'][option].split(',')]
    assert main(argv=argv) == 0, 'docstring style findings above'
