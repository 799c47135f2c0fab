#!/usr/bin/env bash
# Fault trials: kill -9 a run at random points, rerun the same command, and check that the
# result equals an uninterrupted run's (timings aside). Also write faults: a file-size limit.
#
#   [KINDS="train replay stability capacity"] scripts/fault_trials.sh [KILLS_PER_COMMAND] [BIN]
#
# KILLS_PER_COMMAND (default 5) kill points for each of: train, replay, stability, capacity.
# Then damaged files: a finished replay's and capacity sweep's cell file truncated (the rerun
# names it, sets it aside and redoes the cell, to the same result), a finished train's and a
# replay's pretrained checkpoint truncated (the train's refused in one line naming it; the
# replay's cached one named, set aside and retrained to the same weights). BIN (default
# target/release/experiments, built if missing). Everything runs on the smoke preset in a
# temporary folder; the counts are printed at the end, and the exit status is non-zero if any
# trial did not survive.
set -euo pipefail
cd "$(dirname "$0")/.."
KILLS=${1:-5}
BIN=${2:-target/release/experiments}
[ -x "$BIN" ] || cargo build --release -p experiments
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
DATA=data/lego_100
SCENE="$WORK/sphere_64"
"$BIN" --quiet scene sphere --size 64 --out "$SCENE" > /dev/null
tried=0
survived=0
damaged_tried=0
damaged_ok=0

# The comparable content of a finished run in $1 (a folder) for command kind $2.
digest() {
  case $2 in
    train) sha256sum "$1/checkpoint.safetensors" | cut -d' ' -f1 ;;
    # tidy.csv without its last column (wall seconds).
    replay | stability) sed 's/,[^,]*$//' "$1/tidy.csv" | sha256sum | cut -d' ' -f1 ;;
    # capacity.csv without train_s (column 19) and render_ms (21).
    capacity) cut -d, -f1-18,20,22- "$1/capacity.csv" | sha256sum | cut -d' ' -f1 ;;
  esac
}

# Runs kind $1 into folder $2 to completion.
run() {
  case $1 in
    train) "$BIN" --threads 1 --quiet train --data "$DATA" --preset smoke --out "$2" > /dev/null 2>&1 ;;
    replay) "$BIN" --threads 2 --quiet replay --preset smoke --data "$DATA" --only A2,CFP --out "$2" > /dev/null 2>&1 ;;
    stability) "$BIN" --threads 2 --quiet stability --preset smoke --data "$DATA" --seeds 3 --only CFP --out "$2" > /dev/null 2>&1 ;;
    capacity) "$BIN" --threads 2 --quiet capacity --scenes "$SCENE" --preset smoke --steps 60 --eval-views 2 --out "$2" > /dev/null 2>&1 ;;
  esac
}

for kind in ${KINDS:-train replay stability capacity}; do
  ref="$WORK/$kind-ref"
  t0=$(date +%s.%N)
  run "$kind" "$ref"
  secs=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }')
  want=$(digest "$ref" "$kind")
  echo "$kind: uninterrupted run ${secs%.*} s"
  for i in $(seq 1 "$KILLS"); do
    dir="$WORK/$kind-$i"
    # Kill points spread over the run, each at a random fraction of its length (never 0).
    at=$(awk -v s="$secs" -v seed="$RANDOM" 'BEGIN { srand(seed); printf "%.2f", s * (0.05 + 0.9 * rand()) }')
    ( run "$kind" "$dir" ) &
    pid=$!
    sleep "$at"
    pkill -9 -P "$pid" 2> /dev/null || true
    kill -9 "$pid" 2> /dev/null || true
    wait "$pid" 2> /dev/null || true
    tried=$((tried + 1))
    if run "$kind" "$dir" && [ "$(digest "$dir" "$kind")" = "$want" ]; then
      survived=$((survived + 1))
      echo "  kill $i at ${at} s: resumed, equal"
    else
      echo "  kill $i at ${at} s: NOT EQUAL or failed"
    fi
  done
done

# Damaged files. $1: kind, $2: a finished run's folder, $3: the file in it to truncate.
# A cell file: the rerun names it, sets it aside and redoes the cell, to the same result.
damage_cell() {
  local dir="$WORK/$1-damaged"
  rm -rf "$dir"; cp -r "$2" "$dir"
  local file="$dir/${3#"$2"/}"
  head -c 40 "$file" > "$file.cut" && mv "$file.cut" "$file"
  damaged_tried=$((damaged_tried + 1))
  local log="$WORK/$1-damaged.log"
  case $1 in
    replay) "$BIN" --threads 2 --quiet replay --preset smoke --data "$DATA" --only A2,CFP --out "$dir" 2> "$log" > /dev/null ;;
    capacity) "$BIN" --threads 2 --quiet capacity --scenes "$SCENE" --preset smoke --steps 60 --eval-views 2 --out "$dir" 2> "$log" > /dev/null ;;
  esac
  if grep -q "$(basename "$file") is damaged" "$log" && [ -f "$file.damaged" ] \
      && [ "$(digest "$dir" "$1")" = "$(digest "$2" "$1")" ]; then
    damaged_ok=$((damaged_ok + 1))
    echo "damaged $1 cell file: named, set aside, redone, equal"
  else
    echo "damaged $1 cell file: NOT handled ($(tail -1 "$log"))"
  fi
}
# A checkpoint: refused in one line naming it.
damage_checkpoint() {
  local what=$1 file=$2
  shift 2
  head -c 100 "$file" > "$file.cut" && mv "$file.cut" "$file"
  damaged_tried=$((damaged_tried + 1))
  local log="$WORK/damaged-ck.log"
  if "$@" > /dev/null 2> "$log"; then
    echo "damaged $what: NOT refused"
  elif [ "$(wc -l < "$log")" -eq 1 ] && grep -q "$file" "$log"; then
    damaged_ok=$((damaged_ok + 1))
    echo "damaged $what: refused: $(cat "$log")"
  else
    echo "damaged $what: refused but not in one line naming it: $(cat "$log")"
  fi
}
# A cached pretrained checkpoint: named, set aside and trained again, to the same weights.
damage_pretrained() {
  local file=$1
  shift
  local want
  want=$(sha256sum "$file" | cut -d' ' -f1)
  head -c 100 "$file" > "$file.cut" && mv "$file.cut" "$file"
  damaged_tried=$((damaged_tried + 1))
  local log="$WORK/damaged-pretrained.log"
  if "$@" > /dev/null 2> "$log" && grep -q "$(basename "$file") is damaged" "$log" && [ -f "$file.damaged" ] \
      && [ "$(sha256sum "$file" | cut -d' ' -f1)" = "$want" ]; then
    damaged_ok=$((damaged_ok + 1))
    echo "damaged pretrained checkpoint: named, set aside, retrained, equal"
  else
    echo "damaged pretrained checkpoint: NOT handled ($(tail -1 "$log"))"
  fi
}
for kind in ${KINDS:-train replay stability capacity}; do
  ref="$WORK/$kind-ref"
  case $kind in
    replay) damage_cell replay "$ref" "$(find "$ref/cells" -maxdepth 1 -name '*.json' | sort | head -1)"
      # (`pretrain`: a replay whose cells are all finished needs no pretrained model.)
      damage_pretrained "$(find "$ref/pretrain" -name checkpoint.safetensors | head -1)" \
        "$BIN" --threads 2 --quiet pretrain --seed 0 --preset smoke --data "$DATA" --out "$ref" ;;
    capacity) damage_cell capacity "$ref" "$(find "$ref/cells" -maxdepth 1 -name '*.json' | sort | head -1)" ;;
    train) damage_checkpoint "train checkpoint" "$ref/checkpoint.safetensors" \
        "$BIN" --threads 1 --quiet train --data "$DATA" --preset smoke --out "$ref" ;;
  esac
done

# A write that fails: a 1-block file-size limit. The run must fail with a message naming a
# file and leave no partial file (a checkpoint is either absent or loads).
wf="$WORK/ulimit"
if (ulimit -f 1; "$BIN" --threads 1 --quiet train --data "$DATA" --preset smoke --out "$wf" > "$WORK/ulimit.log" 2>&1); then
  echo "write fault: the run did not fail"
else
  leftovers=$(find "$wf" -name '.tmp*' 2> /dev/null | wc -l)
  echo "write fault (ulimit -f 1): $(tail -1 "$WORK/ulimit.log"); temporary files left: $leftovers"
fi

echo "kill points tried: $tried, survived: $survived"
echo "damaged files tried: $damaged_tried, handled: $damaged_ok"
[ "$tried" -eq "$survived" ] && [ "$damaged_tried" -eq "$damaged_ok" ]
