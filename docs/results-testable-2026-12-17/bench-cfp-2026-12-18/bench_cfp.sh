#!/usr/bin/env bash
# CFP render speedup at reduced (width 64) and testable (width 128), one run after the
# other with every other job paused.
set -u
cd /work/main
PIDS=$(pgrep -f "experiments (replay --preset testable|--quiet --threads 1 capacity)" | tr '\n' ' ')
[ -n "$PIDS" ] && kill -STOP $PIDS
trap '[ -n "$PIDS" ] && kill -CONT $PIDS' EXIT
for round in 1 2; do
  echo "== reduced round $round"
  /work/runs/experiments --quiet bench --preset reduced --models /work/runs/reduced-cfp --only CFP,dense --scenes data/lego_100 --out /work/runs/bench-reduced-$round 2>&1 | tail -3
  echo "== testable round $round"
  /work/runs/experiments --quiet bench --preset testable --models /work/runs/testable --only CFP,dense --scenes data/lego_100 --out /work/runs/bench-testable-$round 2>&1 | tail -3
done
