#!/bin/bash
# Side by side: the fused step (fp32, bf16) and the PyTorch peer (fp32, --bf16 autocast).
cd /work/main
B=/work/runs/exp-bf16b
P="/work/peer/bin/python /work/shared/peers/peer_nerf.py --data data/lego_100 --threads 2"
O=/work/runs/peer
for round in 1 2; do
  for shape in "64 4 512 200" "256 8 256 60"; do
    set -- $shape
    for p in fp32 bf16; do
      echo "# round $round bench-train $1x$2 $3 rays $p" >> $O/bench.jsonl
      $B --quiet bench-train --width $1 --depth $2 --rays $3 --precision $p --timed 20 | tail -1 >> $O/bench.jsonl
    done
    for flag in "" "--bf16"; do
      echo "# round $round peer $1x$2 $3 rays $flag" >> $O/peer.jsonl
      $P --width $1 --depth $2 --nc 16 --nf 32 --rays $3 --steps $4 $flag | tail -1 >> $O/peer.jsonl
    done
  done
done
