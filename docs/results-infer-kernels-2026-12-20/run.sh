#!/bin/bash
# Renders through the engine, old (bdecee5: nerf::matmul) against new (nerf::kernels), alternated.
cd /work/main
O=/work/runs/infer2; mkdir -p $O
for round in 1 2 3 4; do
  for sc in avx512 avx2; do
    for b in old new; do
      if [ $b = old ]; then B=/tmp/exp-old; else B=/tmp/exp-new2; fi
      if [ $sc = avx2 ]; then ENV="CFP_PORTABLE_GEMM=1 CFP_KERNEL=avx2"; else ENV="X=1"; fi
      D=$O/r$round-$sc-$b
      env $ENV $B --quiet bench --models /work/runs/replay/reduced --only dense,CFP --reps 5 --scenes data/lego_100,data/lego_200 --out $D > $D.log 2>&1
      echo "$(date +%T) round $round $sc $b rc $?" >> $O/progress
    done
  done
done
echo end >> $O/progress
