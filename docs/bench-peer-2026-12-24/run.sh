#!/bin/bash
# Side by side, 2 threads, nothing else running (the replay lanes paused with SIGSTOP):
# the fused step (fp32, bf16) and the PyTorch peer (fp32, --bf16 autocast), two rounds.
# B: this session's release binary; PEER: a venv with torch, PEER_NERF: the peer script
# (both outside the project).
cd "$(dirname "$0")/../.."
B=${B:-target/release/experiments}
PEER_NERF=${PEER_NERF:?set PEER_NERF to the PyTorch peer script peer_nerf.py (not part of this project)}
P="${PEER:-/tmp/tv}/bin/python $PEER_NERF --data data/lego_100 --threads 2"
O=${OUT:-docs/bench-peer-2026-12-24}
for round in 1 2; do
  for shape in "256 8 256" "64 4 512"; do
    set -- $shape
    for p in fp32 bf16; do
      echo "# round $round bench-train $1x$2 $3 rays $p" >> $O/bench.jsonl
      $B --quiet bench-train --width $1 --depth $2 --rays $3 --nc 16 --nf 32 --precision $p --timed 20 | tail -1 >> $O/bench.jsonl
    done
    for flag in "" "--bf16"; do
      echo "# round $round peer $1x$2 $3 rays $flag" >> $O/peer.jsonl
      $P --width $1 --depth $2 --nc 16 --nf 32 --rays $3 --steps 200 $flag >> $O/peer.jsonl
    done
  done
done
