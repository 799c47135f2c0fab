#!/bin/bash
# The four-scene capacity sweep at 3 TMAC, trimmed (--min-steps 500), timed alone.
set -e
cd /work/main
D=/work/runs/hour3e12
B=$D/experiments
start=$(date +%s)
echo "start $(date -u +%FT%TZ)"
$B scene all --size 64 --out $D/scenes
$B --quiet --threads 1 capacity --scenes data/lego_100,$D/scenes/sphere_64,$D/scenes/checker_64,$D/scenes/boxes_64 \
  --preset reduced --rays 256 --sigma-bias-init 0.1 --eval-views 5 --work 3e12 --target-db 18,20,25,30 \
  --min-steps 500 --jobs 2 --descend 3 --out $D/sweep
end=$(date +%s)
echo "end $(date -u +%FT%TZ) wall $((end-start)) s"
