"""numba and filterpy are optional extras (issue 18 items 6-7): without numba the fast offline replay
declines with the reason and the exact engine gives the same estimates; numba's compiled kernels
are cached outside the source tree and a compile is announced."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from _foreign_bag import write_foreign_bag
from flexjoint_estimation import batch
from flexjoint_estimation.bagreplay import replay_offline
from flexjoint_estimation.pipeline import EstimatorSettings
from test_fast_replay import MODEL, assert_same, lin  # noqa: F401  (lin: the module's record fixture)

ROOT = Path(__file__).resolve().parents[2]
SRC_PATHS = os.pathsep.join(str(ROOT / "src" / p) for p in
                            ("flexjoint_sim", "flexjoint_estimation", "flexjoint_control", "flexjoint_ilc"))


def run_python(code, **env):
    e = {**os.environ, "PYTHONPATH": SRC_PATHS, **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=300)


def test_fast_engine_declines_without_numba(tmp_path, lin, monkeypatch):  # noqa: F811
    bag = write_foreign_bag(tmp_path / "b", lin)
    s = EstimatorSettings(filter="kkf_ag")
    reference = replay_offline(bag, s, model=MODEL)          # the fast engine where numba is installed
    monkeypatch.setattr(batch, "HAVE_NUMBA", False)
    res = replay_offline(bag, s, model=MODEL)
    assert res.engine == "exact" and res.fast_reason == "numba is not installed"
    assert_same(res, reference)
    with pytest.raises(ValueError, match="numba is not installed"):
        replay_offline(bag, s, model=MODEL, engine="fast")
    assert batch.ensure_compiled() == 0.0


def test_modules_import_and_decline_when_numba_cannot_be_imported():
    """A machine without numba: `import numba` fails; the estimation modules still import and say why."""
    out = run_python(
        "import sys; sys.modules['numba'] = None\n"          # makes `import numba` raise ImportError
        "import numpy as np\n"
        "from flexjoint_estimation import batch, bagreplay, smoother, replay\n"
        "assert not batch.HAVE_NUMBA\n"
        "print(batch.run_clean('kkf_ag', None, None, np.zeros(3), np.zeros(3), np.zeros(3))[1])\n"
        "print(smoother._compiled_pass(None, None, None, None))\n")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:2] == ["numba is not installed", "None"]


def test_no_package_module_imports_filterpy():
    for path in sorted((ROOT / "src").glob("*/*/*.py")):
        assert "filterpy" not in path.read_text(), f"{path.name}: filterpy is a dev-only reference"


@pytest.mark.slow
@pytest.mark.skipif(not batch.HAVE_NUMBA, reason="numba (optional extra) is not installed")
def test_numba_cache_outside_the_sources_and_compile_announced(tmp_path):
    cache = tmp_path / "xdg"
    code = "from flexjoint_estimation import batch\nprint(batch.numba_cache_dir())\nbatch.ensure_compiled()\n"
    env = {"XDG_CACHE_HOME": str(cache), "NUMBA_CACHE_DIR": ""}
    before = set((ROOT / "src").rglob("*.nbi"))
    first = run_python(code, **env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == str(cache / "flexjoint" / "numba")
    assert "compiling the replay kernels with numba" in first.stderr and "kernels ready" in first.stderr
    assert list((cache / "flexjoint" / "numba").rglob("batch.kf_pass-*.nbi")), "no cache index written"
    assert set((ROOT / "src").rglob("*.nbi")) == before, "numba wrote its cache into src/"
    second = run_python(code, **env)                      # loads from the cache: nothing to announce
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr
    explicit = run_python(code, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    assert explicit.stdout.strip() == str(tmp_path / "mine") and list((tmp_path / "mine").rglob("*.nbi"))
