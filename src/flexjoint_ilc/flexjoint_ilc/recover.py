"""recover: make a killed recording readable again (what `ros2 bag reindex` + `mcap recover` do).

    recover BAG [BAG ...]

For each rosbag2/MCAP folder: a storage file without its MCAP footer (the recorder was killed) is
rewritten with the mcap library's writer from every record up to the first one that does not
parse or fails its CRC; the original is kept beside it as `<file>.damaged`. metadata.yaml is then
regenerated from the files, with `flexjoint.recovered: 'true'` in its custom_data, so the bag
opens in `ros2 bag info`, rosbags and mcap's default reader. The trainer refuses a recovered bag
that misses samples, naming what it misses.

Exit code: 0 when every bag is readable afterwards, 2 when one holds nothing recoverable.
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="recover", description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="+", help="rosbag2 folders (MCAP storage)")
    a = ap.parse_args(argv)
    from .bagio import TYPESTORE                  # after parsing: `recover --help` imports no rosbags
    from .mcapbag import RecoverError, recover_bag
    rc = 0
    for bag in a.bags:
        try:
            rep = recover_bag(bag, TYPESTORE)
        except (RecoverError, OSError) as e:
            print(f"recover: {bag}: {e}", file=sys.stderr)
            rc = 2
            continue
        for f in rep["files"]:
            if f["status"] == "intact":
                print(f"recover: {bag}: {f['file']} intact ({f['messages']} messages)")
            else:
                print(f"recover: {bag}: {f['file']} was cut off ({f['stopped']}): {f['messages']} messages kept, "
                      f"{f['dropped_tail_bytes']} bytes dropped; original kept as {f['damaged_copy']}")
        print(f"recover: {bag}: metadata.yaml regenerated, {sum(rep['topics'].values())} messages on "
              f"{len(rep['topics'])} topics" + (" (marked recovered)" if rep["recovered"] else ""))
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
