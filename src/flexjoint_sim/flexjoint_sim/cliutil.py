"""What every console_script needs before its heavy imports (issue 19: `--help` <= 0.6 s).

A console_script answers `--help` and argument errors after importing argparse and light modules
only; numba, scipy, Pinocchio, rosbags and rclpy are imported after parsing (a node's after its
`--help` check). This module is stdlib only; test/launch/test_cli_imports.py holds every
console_script to the rule.
"""
from __future__ import annotations

import ast
import importlib.util
from pathlib import Path


def module_doc(module: str) -> str:
    """The docstring of `module`, read from its source without executing it (so without its imports):
    a light parser's description stays the heavy module's own docstring, one text in one place."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise ImportError(f"no Python source for {module}")
    return ast.get_docstring(ast.parse(Path(spec.origin).read_text(encoding="utf-8")), clean=False) or ""


def parse_then_run(module: str, parser, argv=None):
    """A console_script whose module is heavy: `parser()` (built from light names) answers --help and
    argument errors; then `module` is imported and its main(argv), which parses the same parser,
    runs. The module keeps its main() for callers that import it."""
    parser().parse_args(argv)
    return importlib.import_module(module).main(argv)


def help_requested(doc: str | None, args=None) -> bool:
    """`-h` / `--help` before any `--ros-args`: print the executable's usage (its module docstring)
    and return True, so that the caller exits 0 without starting a node. ROS arguments after
    `--ros-args` are never read as ours."""
    import sys
    argv = list(sys.argv[1:] if args is None else args[1:])
    if "--ros-args" in argv:
        argv = argv[:argv.index("--ros-args")]
    if not ({"-h", "--help"} & set(argv)):
        return False
    print((doc or "").strip() + "\n\nROS arguments: --ros-args -p name:=value ... | --params-file FILE "
          "| -r from:=to", flush=True)
    return True


def node_main(module: str, args=None) -> None:
    """A node's console_script: `--help` from the node module's docstring, read without importing the
    module (its rclpy, numpy and algorithm imports); otherwise that module's main(args)."""
    if help_requested(module_doc(module), args):
        return
    importlib.import_module(module).main(args)
