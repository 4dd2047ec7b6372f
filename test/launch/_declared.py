"""Build nodes in this process from command-line parameter sources and report what they declared.

    python _declared.py '<json list of {"factory", "name", "namespace", "files", "params"}>'

Each node gets exactly the `--ros-args` a launch file's Node action gives its process
(`-r __node:=`, `-r __ns:=`, `--params-file` per file in order, the dict parameters last), so
rcl's own params-file parser decides which sections apply. Prints one JSON line: per node the
parameter names it was given and never declared (rosutil.undeclared_overrides), the QoS
overrides it was given, and the error its constructor raised, if any. A separate process:
rclpy's default context is global and the nodes use it.
"""
import importlib
import json
import sys
import tempfile

import rclpy
import yaml

from flexjoint_sim.rosutil import close_node, undeclared_overrides


def check(item: dict) -> dict:
    mod, cls = item["factory"].split(":")
    factory = getattr(importlib.import_module(mod), cls)
    args = ["node", "--ros-args", "-r", f"__node:={item['name']}"]
    if item.get("namespace"):
        args += ["-r", f"__ns:={item['namespace']}"]
    for f in item["files"]:
        args += ["--params-file", f]
    tmp = None
    if item.get("params"):
        tmp = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False)
        yaml.safe_dump({"/**": {"ros__parameters": item["params"]}}, tmp)
        tmp.close()
        args += ["--params-file", tmp.name]
    rclpy.init(args=args)
    node = None
    out = {"name": item["name"], "undeclared": [], "qos": {}, "error": ""}
    try:
        node = factory()
        out["undeclared"] = undeclared_overrides(node)
        out["qos"] = {n: p.value for n, p in node._parameter_overrides.items() if n.startswith("qos_overrides.")}
        out["declared_qos"] = sorted(n for n in node._parameters if n.startswith("qos_overrides."))
    except Exception as e:                       # reported to the test, which fails with it
        out["error"] = f"{type(e).__name__}: {' '.join(str(e).split())}"
    finally:
        close_node(node)
    return out


if __name__ == "__main__":
    print(json.dumps([check(item) for item in json.loads(sys.argv[1])]))
