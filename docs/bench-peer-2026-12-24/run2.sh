#!/bin/bash
# Rounds 3-5: bf16 only, ours (after the elementwise commit) then the peer, alternating,
# 2 threads, nothing else running (the replay lanes paused).
cd "$(dirname "$0")/../.."
B=${B:-target/release/experiments}
PEER_NERF=${PEER_NERF:?set PEER_NERF to the PyTorch peer script peer_nerf.py (not part of this project)}
P="${PEER:-/tmp/tv}/bin/python $PEER_NERF --data data/lego_100 --threads 2"
O=${OUT:-docs/bench-peer-2026-12-24}
for round in 3 4 5; do
  for shape in "256 8 256" "64 4 512"; do
    set -- $shape
    echo "# round $round bench-train $1x$2 $3 rays bf16" >> $O/bench.jsonl
    $B --quiet bench-train --width $1 --depth $2 --rays $3 --nc 16 --nf 32 --precision bf16 --timed 20 | tail -1 >> $O/bench.jsonl
    echo "# round $round peer $1x$2 $3 rays --bf16" >> $O/peer.jsonl
    $P --width $1 --depth $2 --nc 16 --nf 32 --rays $3 --steps 200 --bf16 >> $O/peer.jsonl
  done
done
