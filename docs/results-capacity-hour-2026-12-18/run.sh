#!/bin/bash
# The four-scene capacity sweep at equal work, timed alone. Resumable: rerun the same script.
set -u
BIN=/work/runs/experiments-narrow
OUT=/work/runs/hour
cd /work/main
date +%s > $OUT/start.$(date +%s)
if [ ! -d $OUT/scenes/sphere_64 ]; then $BIN scene all --size 64 --out $OUT/scenes; fi
$BIN --quiet --threads 1 capacity --scenes data/lego_100,$OUT/scenes/sphere_64,$OUT/scenes/checker_64,$OUT/scenes/boxes_64 \
  --preset reduced --rays 256 --sigma-bias-init 0.1 --eval-views 5 --work 1e12 --target-db 18,20,25,30 \
  --jobs 2 --descend 3 --out $OUT/sweep
echo "rc $?"
date +%s > $OUT/end.$(date +%s)
