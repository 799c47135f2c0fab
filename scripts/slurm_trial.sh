#!/usr/bin/env bash
# The smoke replay as Slurm jobs on a real one-node cluster, checked against a local run.
#
#   scripts/slurm_trial.sh [BIN]
#
# Starts the cluster (scripts/slurm_cluster.sh: installs Slurm and munge if absent, needs
# root), writes the submission with `plan --scheduler slurm --task-threads 1`, submits it,
# kills two cell tasks once each has saved a checkpoint (one by `scancel --signal=KILL`, which
# Slurm delivers as SIGTERM and then SIGKILL, as a preemption; one by SIGKILL to the process
# at once, as a crash), requeues them (`scontrol requeue`), and waits for the array and merge.
# Then checks that the killed cells' logs show them resumed from their saves, that no lock or partial
# save is left, and that `tidy.csv` equals a local `replay --preset smoke` on one thread
# column by column (wall seconds aside). Then plans again with `--resume` and checks that
# only merge is left to submit. Then a capacity sweep of three sizes through its Slurm plan,
# its capacity.csv compared with a local run's (timings aside), and a pilot of one candidate
# on two seeds the same way (pilot.csv). BIN defaults to target/release/experiments (built if
# missing). Exits non-zero on any difference.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/experiments}
[ -x "$BIN" ] || cargo build --release -p experiments
BIN=$(realpath "$BIN")

if [ -z "${SLURM_CONF:-}" ]; then
    exec scripts/slurm_cluster.sh run "$0" "$BIN"
fi

WORK=$(mktemp -d)
# KEEP=1 keeps the work folder (logs, cells) for a look after a failure.
[ -n "${KEEP:-}" ] || trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/bin"
ln -s "$BIN" "$WORK/bin/experiments"
export PATH="$WORK/bin:$PATH"
OUT="$WORK/slurm"
LOCAL="$WORK/local"
fail() { echo "slurm_trial: FAIL: $*" >&2; squeue >&2 || true; [ -z "${KEEP:-}" ] || echo "slurm_trial: kept $WORK" >&2; exit 1; }
say() { echo "slurm_trial: $*" >&2; }

# Waits until the queue is empty (at most $1 seconds).
wait_queue() {
    for _ in $(seq 1 "$1"); do
        [ -z "$(squeue -h 2>/dev/null)" ] && return
        sleep 1
    done
    fail "jobs still queued after $1 s"
}

# Checks that CSV $1 (under Slurm) equals CSV $2 (local) with the columns named in $3
# (space-separated: the timings) left out; $4 names the table in the messages.
same_but() {
    local strip='BEGIN { n = split(cols, c, " "); for (i = 1; i <= n; i++) want[c[i]] = 1 }
        NR == 1 { for (i = 1; i <= NF; i++) if ($i in want) drop[i] = 1 }
        { out = ""; for (i = 1; i <= NF; i++) if (!(i in drop)) out = out (out == "" ? "" : ",") $i; print out }'
    awk -F, -v cols="$3" "$strip" "$1" > "$WORK/a.csv"
    awk -F, -v cols="$3" "$strip" "$2" > "$WORK/b.csv"
    if ! diff -q "$WORK/a.csv" "$WORK/b.csv" > /dev/null; then
        diff "$WORK/a.csv" "$WORK/b.csv" | head -n 20 >&2
        fail "$4 under Slurm differs from the local run's"
    fi
    say "$4: $(($(wc -l < "$WORK/a.csv") - 1)) rows, equal to the local run's in every column but $3"
}

t0=$(date +%s)
experiments plan --preset smoke --data data/lego_100 --out "$OUT" --scheduler slurm --task-threads 1 > "$WORK/submit.sh"
bash "$WORK/submit.sh" > "$WORK/submitted.txt"
cells_txt=$(ls "$OUT"/cells-*.txt)
n_cells=$(wc -l < "$cells_txt")
array=$(squeue -h -n cfp-cells -o %F | head -n1)
[ -n "$array" ] || fail "no cfp-cells array in the queue after submitting"
say "submitted: pretraining, an array of $n_cells cells (job $array), merge"

# Waits for a running cell (not $1) that has saved at least one checkpoint; prints its task.
running_saved() {
    local task id
    for _ in $(seq 1 3000); do
        for task in $(squeue -h -j "$array" -t RUNNING -o %K 2>/dev/null); do
            id=$(sed -n "${task}p" "$cells_txt" | cut -d' ' -f1)
            if [ "$task" != "$1" ] && [ -f "$OUT/cells/$id.partial/progress.json" ]; then
                echo "$task"
                return
            fi
        done
        sleep 0.1
    done
    fail "no running cell saved a checkpoint"
}

# Kills task $1 by way $2 (scancel: Slurm's SIGTERM then SIGKILL, as a preemption or
# `scancel --signal=KILL` does; kill9: SIGKILL to the process at once, as a node's crash),
# then requeues it once it has left the node.
kill_and_requeue() {
    local task=$1 id state
    id=$(sed -n "${task}p" "$cells_txt" | cut -d' ' -f1)
    case $2 in
        scancel) scancel --signal=KILL "${array}_$task" ;;
        kill9) pkill -KILL -f "run-cell $id " ;;
    esac
    # A job started again within the second of its kill is refused by slurmd (its credential
    # was revoked then): requeued once it has left the node, and a little after.
    for _ in $(seq 1 300); do
        state=$(squeue -h -t all -j "${array}_$task" -o %T 2>/dev/null || true)
        case $state in RUNNING | COMPLETING) sleep 0.1 ;; *) break ;; esac
    done
    [ -f "$OUT/cells/$id.json" ] && fail "the killed cell $id finished anyway (killed too late)"
    say "task ${array}_$task (cell $id) killed by $2 after its first save: $state; requeued"
    sleep 2
    scontrol requeue "${array}_$task"
    # A requeued job waits two minutes before it may start again; it may start now.
    scontrol update jobid="${array}_$task" StartTime=now
    victims="$victims $id"
}

victims=""
first=$(running_saved 0)
kill_and_requeue "$first" scancel
kill_and_requeue "$(running_saved "$first")" kill9

wait_queue 3600
say "the array and merge ended after $(( $(date +%s) - t0 )) s"

for id in $victims; do
    log="$OUT/logs/$id.log"
    [ "$(grep -c '^== ' "$log")" -ge 2 ] || fail "$log does not show two attempts"
    grep "cell $id: resumed at retraining step" "$log" >&2 || fail "$log does not show the cell resuming from its save"
done
[ -f "$OUT/tidy.csv" ] || { cat "$OUT/logs/merge.log" >&2; fail "merge wrote no tidy.csv"; }
leftover=$(find "$OUT" -name '*.lock' -o -name '*.partial' | head -n3)
[ -z "$leftover" ] || fail "left behind: $leftover"

say "the same replay locally on one thread"
experiments --threads 1 --quiet replay --preset smoke --data data/lego_100 --out "$LOCAL" --jobs 1 > /dev/null 2>&1 \
    || fail "the local replay failed"

same_but "$OUT/tidy.csv" "$LOCAL/tidy.csv" "wall_s" tidy.csv

experiments plan --preset smoke --data data/lego_100 --out "$OUT" --scheduler slurm --task-threads 1 --resume \
    > "$WORK/resume.sh" 2> "$WORK/resume.err"
grep -q -- "--array" "$WORK/resume.sh" && fail "plan --resume still submits cells"
grep -q "cfp-pretrain" "$WORK/resume.sh" && fail "plan --resume still submits pretraining"
grep -q "cfp-merge" "$WORK/resume.sh" || fail "plan --resume does not submit merge"
say "$(cat "$WORK/resume.err")"
# A small capacity sweep the same way: the array, the closing run and --retime after it.
say "a capacity sweep of three sizes through the Slurm plan"
SCENE="$WORK/sphere_64"
experiments --quiet scene sphere --size 64 --out "$SCENE" > /dev/null
cap=(capacity --scenes "$SCENE" --preset smoke --steps 60 --eval-views 2 --grid 2x16-16+32,2x32-16+32,4x32-16+32)
experiments "${cap[@]}" --out "$WORK/cap-slurm" --plan --scheduler slurm --task-threads 1 > "$WORK/cap.sh"
bash "$WORK/cap.sh" > /dev/null
wait_queue 1800
[ -f "$WORK/cap-slurm/capacity.csv" ] || { cat "$WORK/cap-slurm/logs/merge.log" >&2; fail "the capacity merge wrote no capacity.csv"; }
experiments --threads 1 --quiet "${cap[@]}" --out "$WORK/cap-local" --jobs 1 > /dev/null 2>&1 || fail "the local capacity sweep failed"
same_but "$WORK/cap-slurm/capacity.csv" "$WORK/cap-local/capacity.csv" "train_s render_ms" capacity.csv
# The pilot the same way: a tiny candidate on two seeds, a task each, the report after.
say "a pilot of one candidate on two seeds through the Slurm plan"
pil=(pilot --data-root data --candidate lego_100:2x16:8+8:64:160 --seeds 0,1)
experiments "${pil[@]}" --out "$WORK/pilot-slurm" --plan --scheduler slurm --task-threads 1 > "$WORK/pilot.sh"
bash "$WORK/pilot.sh" > /dev/null
wait_queue 1800
[ -f "$WORK/pilot-slurm/pilot.csv" ] || { cat "$WORK/pilot-slurm/logs/merge.log" >&2; fail "the pilot's report wrote no pilot.csv"; }
experiments --threads 1 --quiet "${pil[@]}" --out "$WORK/pilot-local" --jobs 1 > /dev/null 2>&1 || fail "the local pilot failed"
# replay_h is read from s_per_step: a timing too.
same_but "$WORK/pilot-slurm/pilot.csv" "$WORK/pilot-local/pilot.csv" "train_s s_per_step replay_h" pilot.csv
say "PASS in $(( $(date +%s) - t0 )) s"
