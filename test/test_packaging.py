"""package.xml against the code (issue 18 item 1): every import a package's modules make (AST) maps
to a rosdep key its package.xml declares, every declared key is used, cross-package imports follow
the layering sim <- estimation <- control <- ilc, and licence / maintainer agree everywhere.

The Python-module -> rosdep-key table below is the one place that says how an import is installed
on a ROS machine (keys as ros/rosdistro's rosdep/python.yaml and base.yaml name them).
"""
import ast
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
LAYERS = ("flexjoint_sim", "flexjoint_estimation", "flexjoint_control", "flexjoint_ilc")   # low -> high

# Python top-level module -> rosdep key
ROSDEP = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "numba": "python3-numba",                 # optional at run time (batch.HAVE_NUMBA), apt has it
    "pinocchio": "pinocchio",                 # a ROS package of the jazzy distribution (ros-jazzy-pinocchio)
    # python-control (ch7_analysis): rosdistro has no python3-control key, only this pip rule
    "control": "python-control-pip",
    "rosbags": "python3-rosbags-pip",
    # the mcap reader has no key of its own: mcap-ros2-support (pip) requires mcap, mcap requires
    # zstandard and lz4 (the chunk codecs columnar.py decodes)
    "mcap": "mcap-ros2-support",
    "mcap_ros2": "mcap-ros2-support",
    "zstandard": "mcap-ros2-support",
    "lz4": "mcap-ros2-support",
    "pytest": "python3-pytest",
    "filterpy": "python3-filterpy-pip",      # dev reference only
    "ament_flake8": "ament_flake8",
    "ament_pep257": "ament_pep257",
    # launch files (launch/*.launch.py)
    "launch": "launch",
    "launch_ros": "launch_ros",
    "ament_index_python": "ament_index_python",
}
# keys no module imports: the tools that run a package's files
RUNS_FILES = {"ros2launch": "the `ros2 launch` verb runs launch/*.launch.py"}
# imported only inside `try: ... except ImportError`, with no rosdep key: never declared
OPTIONAL_WITHOUT_KEY = {"threadpoolctl": ("BLAS thread-pool provenance in result files (results.py); one BLAS "
                                  "thread per pool worker (tasks.py); pip, requirements.txt"),
                        "ray": "the optional Ray engine of replay batch / sweep (flexjoint_sim.tasks; pip)"}
# ROS packages import under their own name
ROS_PREFIXES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "std_srvs")
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def rosdep_key(module: str) -> str:
    if module in ROSDEP:
        return ROSDEP[module]
    if module in ROS_PREFIXES or module.endswith(ROS_SUFFIXES) or module in LAYERS:
        return module
    raise AssertionError(f"import {module!r}: add its rosdep key to ROSDEP in test/test_packaging.py")


CATCH_IMPORT_ERROR = {"ImportError", "ModuleNotFoundError", "Exception", "BaseException"}


def _catches_import_error(handler) -> bool:
    t = handler.type
    names = [t] if not isinstance(t, ast.Tuple) else t.elts
    return t is None or any(isinstance(n, ast.Name) and n.id in CATCH_IMPORT_ERROR for n in names)


def _guarded(tree) -> set:
    """Import nodes inside a try whose handlers catch ImportError (optional imports)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(_catches_import_error(h) for h in node.handlers):
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def imports(files) -> dict:
    """top-level module -> {(file, optional)} of every absolute import in the files."""
    out = {}
    for f in files:
        tree = ast.parse(f.read_text())
        guarded = _guarded(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != "setuptools":
                    out.setdefault(top, set()).add((f.name, id(node) in guarded))
    return out


def package(name):
    return parse_package(str(SRC / name / "package.xml"))


def module_files(name):
    """The package's modules and its launch files (installed and run on a ROS machine)."""
    return sorted((SRC / name / name).rglob("*.py")) + sorted((SRC / name / "launch").glob("*.launch.py"))


def test_every_package_is_found():
    assert sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file()) == sorted(LAYERS)


@pytest.mark.parametrize("name", LAYERS)
def test_third_party_imports_are_declared(name):
    pkg = package(name)
    run = {d.name for d in pkg.exec_depends + pkg.build_export_depends}
    test = run | {d.name for d in pkg.test_depends}
    missing = []
    for files, declared, kind in ((module_files(name), run, "exec_depend"),
                                  (sorted((SRC / name / "test").rglob("*.py")), test, "test_depend")):
        for mod, where in imports(files).items():
            if mod in LAYERS:
                continue                               # test_cross_package_imports
            if mod in OPTIONAL_WITHOUT_KEY:
                assert all(opt for _, opt in where), f"{mod} is optional: import it inside try/except ImportError"
                continue
            key = rosdep_key(mod)
            if key not in declared:
                missing.append(f"<{kind}>{key}</{kind}>  (import {mod}: {sorted(f for f, _ in where)})")
    assert not missing, f"{name}/package.xml lacks:\n  " + "\n  ".join(missing)


@pytest.mark.parametrize("name", LAYERS)
def test_declared_dependencies_are_used(name):
    pkg = package(name)
    used = {rosdep_key(m) for m in imports(module_files(name)) if m not in OPTIONAL_WITHOUT_KEY}
    tests = {rosdep_key(m) for m in imports(sorted((SRC / name / "test").rglob("*.py")))}
    if any((SRC / name / "launch").glob("*.launch.py")):
        used |= set(RUNS_FILES)
    unused = sorted({d.name for d in pkg.exec_depends} - used)
    assert not unused, f"{name}/package.xml declares exec_depends no module imports: {unused}"
    unused = sorted({d.name for d in pkg.test_depends} - tests - used)
    assert not unused, f"{name}/package.xml declares test_depends no test imports: {unused}"


@pytest.mark.parametrize("name", LAYERS)
def test_cross_package_imports_are_declared_and_layered(name):
    pkg = package(name)
    declared = {d.name for d in pkg.exec_depends}
    for mod, where in imports(module_files(name)).items():
        if mod in LAYERS and mod != name:
            files = sorted(f for f, _ in where)
            assert LAYERS.index(mod) < LAYERS.index(name), \
                f"{name} imports {mod} ({files}) against the layering {' <- '.join(LAYERS)}"
            assert mod in declared, f"{name} imports {mod} ({files}) without <exec_depend>{mod}</exec_depend>"


def test_declared_package_graph_is_acyclic_and_layered():
    for name in LAYERS:
        for d in package(name).exec_depends:
            if d.name in LAYERS:
                assert LAYERS.index(d.name) < LAYERS.index(name), (name, d.name)


def test_the_checks_see_a_missing_and_a_stale_key(tmp_path):
    """Negative control: the AST scan finds a fresh import, and the table refuses an unknown module."""
    f = tmp_path / "m.py"
    f.write_text("import numpy as np\ntry:\n    import threadpoolctl\nexcept ImportError:\n    pass\n"
                 "from flexjoint_sim import fanuc\nimport os.path\n")
    found = imports([f])
    assert set(found) == {"numpy", "threadpoolctl", "flexjoint_sim"}
    assert found["threadpoolctl"] == {("m.py", True)} and found["numpy"] == {("m.py", False)}
    with pytest.raises(AssertionError, match="add its rosdep key"):
        rosdep_key("some_new_library")


def _setup_kwargs(name) -> dict:
    tree = ast.parse((SRC / name / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    return {k.arg: k.value.value for k in call.keywords if isinstance(k.value, ast.Constant)}


@pytest.mark.parametrize("name", LAYERS)
def test_license_and_maintainer_agree(name):
    pkg = package(name)
    (m,) = pkg.maintainers
    first = package(LAYERS[0]).maintainers[0]
    assert (m.name, m.email) == (first.name, first.email), "one maintainer entry across the packages"
    kw = _setup_kwargs(name)
    assert (kw["maintainer"], kw["maintainer_email"]) == (m.name, m.email), "setup.py and package.xml disagree"
    assert pkg.licenses == ["Apache-2.0"] == [kw["license"]]
    assert kw["version"] == pkg.version
    for lic in (ROOT / "LICENSE", SRC / name / "LICENSE"):
        text = lic.read_text()
        assert "Apache License" in text and "Version 2.0, January 2004" in text, lic
    assert "LICENSE" in (SRC / name / "setup.py").read_text(), "install LICENSE to share/<pkg>"


def test_lint_settings_and_tests_are_the_same_in_every_package():
    """Each package carries the ROS-usual copies (colcon tests a package on its own); they stay equal."""
    from configparser import ConfigParser
    first = SRC / LAYERS[0]
    ref = ConfigParser()
    ref.read(first / "setup.cfg")
    for name in LAYERS[1:]:
        cfg = ConfigParser()
        cfg.read(SRC / name / "setup.cfg")
        for section in ("flake8", "pep257", "tool:pytest"):
            assert dict(cfg[section]) == dict(ref[section]), f"{name}/setup.cfg [{section}] differs from {first.name}'s"
        for test in ("test_flake8.py", "test_pep257.py"):
            assert (SRC / name / "test" / test).read_text() == (first / "test" / test).read_text(), (name, test)
