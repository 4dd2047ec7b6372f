#!/bin/sh
# make test-stress: run a command (default: the graph tests) under two busy-loop CPU hogs, the
# load that made lockstep leave the twin on a 2-core machine (issue 10). The hogs are this
# script's children and are killed by pid when the command ends, also on Ctrl-C.
set -u
hog() { sh -c 'while :; do :; done' >/dev/null 2>&1 </dev/null & echo $!; }
H1=$(hog)
H2=$(hog)
trap 'kill $H1 $H2 2>/dev/null' EXIT
trap 'exit 130' INT TERM
echo "test-stress: CPU hogs pids $H1 $H2 (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
"$@"
rc=$?
echo "test-stress: exit $rc (load average: $(cut -d' ' -f1-3 /proc/loadavg))"
exit $rc
