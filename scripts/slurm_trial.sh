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
# only merge is left to submit. Then the stability study on three seeds, a capacity sweep of
# three sizes and a pilot of one candidate on two seeds the same way, one cell of each killed
# (scancel) and requeued: tidy.csv, capacity.csv and pilot.csv compared with a local run's
# (timings aside), `--resume` left with nothing to submit. BIN defaults to target/release/experiments (built if missing).
# Exits non-zero on any difference.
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

# The study being checked: its out folder, its cell list, its array's job id, where a cell's
# save and its result appear (@ID@ for the cell's id) and the line its log shows when it
# resumes from a save; the cells killed mid-way (victims) and the tasks killed so far.
STUDY_OUT= CELLS_TXT= ARRAY= SAVED= DONE= RESUMED= victims="" killed=""

# Submits the plan in file $1 for the study in $2; sets CELLS_TXT and ARRAY.
submit() {
    STUDY_OUT=$2 victims="" killed=""
    bash "$1" > "$WORK/submitted.txt"
    CELLS_TXT=$(ls "$STUDY_OUT"/cells-*.txt)
    ARRAY=$(squeue -h -n cfp-cells -o %F | head -n1)
    [ -n "$ARRAY" ] || fail "no cfp-cells array in the queue after submitting $2"
    say "submitted $2: an array of $(wc -l < "$CELLS_TXT") cells (job $ARRAY) and what it depends on"
}

cell_of() { sed -n "${1}p" "$CELLS_TXT" | cut -d' ' -f1; }

# Waits for a running cell (not one of the tasks killed so far) that has saved at least
# once; prints its task.
running_saved() {
    local task id
    for _ in $(seq 1 3000); do
        for task in $(squeue -h -j "$ARRAY" -t RUNNING -o %K 2>/dev/null); do
            id=$(cell_of "$task")
            case " $killed " in *" $task "*) continue ;; esac
            if [ -f "${SAVED//@ID@/$id}" ]; then
                echo "$task"
                return
            fi
        done
        sleep 0.1
    done
    fail "no running cell of $STUDY_OUT saved a checkpoint"
}

# Kills task $1 by way $2 (scancel: Slurm's SIGTERM then SIGKILL, as a preemption or
# `scancel --signal=KILL` does; kill9: SIGKILL to the process at once, as a node's crash),
# then requeues it once it has left the node.
kill_and_requeue() {
    local task=$1 id state
    id=$(cell_of "$task")
    case $2 in
        scancel) scancel --signal=KILL "${ARRAY}_$task" ;;
        kill9) pkill -KILL -f "run-cell $id " ;;
    esac
    # A job started again within the second of its kill is refused by slurmd (its credential
    # was revoked then): requeued once it has left the node, and a little after.
    for _ in $(seq 1 300); do
        state=$(squeue -h -t all -j "${ARRAY}_$task" -o %T 2>/dev/null || true)
        case $state in RUNNING | COMPLETING) sleep 0.1 ;; *) break ;; esac
    done
    say "task ${ARRAY}_$task (cell $id) killed by $2 after its first save: $state; requeued"
    sleep 2
    scontrol requeue "${ARRAY}_$task"
    # A requeued job waits two minutes before it may start again; it may start now.
    scontrol update jobid="${ARRAY}_$task" StartTime=now
    killed="$killed $task"
}

# Kills (by way $1) and requeues a running cell that has saved. A kill can land after the
# cell wrote its result, before it exited (a short smoke cell, a loaded machine): that cell is
# requeued too, must leave no lock or save behind, and another is killed, up to five times.
kill_one() {
    local task id
    for _ in 1 2 3 4 5; do
        task=$(running_saved)
        kill_and_requeue "$task" "$1"
        id=$(cell_of "$task")
        if [ ! -f "${DONE//@ID@/$id}" ]; then
            victims="$victims $id"
            return
        fi
        say "cell $id had written its result before the kill: requeued, another killed"
    done
    fail "five kills in a row landed after their cell's end"
}

# After the queue has emptied: each killed cell's log shows two attempts and the resumption,
# and no lock or partial save is left.
check_victims() {
    local id log leftover
    for id in $victims; do
        log="$STUDY_OUT/logs/$id.log"
        [ "$(grep -c '^== ' "$log")" -ge 2 ] || fail "$log does not show two attempts"
        grep -- "${RESUMED//@ID@/$id}" "$log" >&2 || fail "$log does not show the cell resuming from its save"
    done
    leftover=$(find "$STUDY_OUT" -name '*.lock' -o -name '*.partial' -o -name '*.partial.json' | head -n3)
    [ -z "$leftover" ] || fail "left behind: $leftover"
}

t0=$(date +%s)
OUT="$WORK/slurm"
experiments plan --preset smoke --data data/lego_100 --out "$OUT" --scheduler slurm --task-threads 1 > "$WORK/submit.sh"
SAVED="$OUT/cells/@ID@.partial/progress.json" DONE="$OUT/cells/@ID@.json" RESUMED="cell @ID@: resumed at retraining step"
submit "$WORK/submit.sh" "$OUT"
kill_one scancel
kill_one kill9
wait_queue 3600
say "the array and merge ended after $(( $(date +%s) - t0 )) s"
[ -f "$OUT/tidy.csv" ] || { cat "$OUT/logs/merge.log" >&2; fail "merge wrote no tidy.csv"; }
check_victims

t1=$(date +%s)
experiments --threads 1 --quiet replay --preset smoke --data data/lego_100 --out "$LOCAL" --jobs 1 > /dev/null 2>&1 \
    || fail "the local replay failed"
say "the same replay locally on one thread: $(( $(date +%s) - t1 )) s"
same_but "$OUT/tidy.csv" "$LOCAL/tidy.csv" "wall_s" tidy.csv

experiments plan --preset smoke --data data/lego_100 --out "$OUT" --scheduler slurm --task-threads 1 --resume \
    > "$WORK/resume.sh" 2> "$WORK/resume.err"
grep -q -- "--array" "$WORK/resume.sh" && fail "plan --resume still submits cells"
grep -q "cfp-pretrain" "$WORK/resume.sh" && fail "plan --resume still submits pretraining"
grep -q "cfp-merge" "$WORK/resume.sh" || fail "plan --resume does not submit merge"
say "$(cat "$WORK/resume.err")"

# Another study the same way: plan it (the command in "$@", --out $1 added; `stability` is
# planned by `plan --stability`, the others by their own --plan), submit it, kill one running
# cell after its first save (scancel) and requeue it, wait, check the killed cell's log, run the
# same study locally on one thread, and compare CSV $2 with the columns $3 left out. Then
# `--resume` must leave no cell to submit.
plan_of() {
    if [ "$1" = stability ]; then
        shift
        experiments plan --stability "$@" --scheduler slurm --task-threads 1
    else
        experiments "$@" --plan --scheduler slurm --task-threads 1
    fi
}
study() {
    local out=$1 csv=$2 timings=$3 name
    shift 3
    name=$(basename "$out")
    plan_of "$@" --out "$out" > "$WORK/$name.sh"
    submit "$WORK/$name.sh" "$out"
    kill_one scancel
    wait_queue 1800
    [ -f "$out/$csv" ] || { cat "$out/logs/merge.log" >&2; fail "$name's closing run wrote no $csv"; }
    check_victims
    experiments --threads 1 --quiet "$@" --out "$WORK/$name-local" --jobs 1 > /dev/null 2>&1 || fail "the local $name failed"
    same_but "$out/$csv" "$WORK/$name-local/$csv" "$timings" "$name's $csv"
    plan_of "$@" --out "$out" --resume > "$WORK/$name-resume.sh" 2> "$WORK/$name-resume.err"
    grep -q -- "--array" "$WORK/$name-resume.sh" && fail "$name's plan --resume still submits cells"
    say "$(cat "$WORK/$name-resume.err")"
}

# The stability study (the failure cells and CFP on three seeds) the same way.
say "the stability study on three seeds through the Slurm plan"
SAVED="$WORK/stab-slurm/cells/@ID@.partial/progress.json" DONE="$WORK/stab-slurm/cells/@ID@.json" RESUMED="cell @ID@: resumed at retraining step"
study "$WORK/stab-slurm" tidy.csv wall_s stability --preset smoke --data data/lego_100 --seeds 3
# A small capacity sweep: three sizes, long enough (1,000 steps; saves every 400) for a kill
# between a cell's first save and its end; the closing run and --retime after the array.
say "a capacity sweep of three sizes through the Slurm plan"
SCENE="$WORK/sphere_64"
experiments --quiet scene sphere --size 64 --out "$SCENE" > /dev/null
SAVED="$WORK/cap-slurm/models/@ID@.partial.json" DONE="$WORK/cap-slurm/cells/@ID@.json" RESUMED="cell @ID@: resuming at step"
study "$WORK/cap-slurm" capacity.csv "train_s render_ms" \
    capacity --scenes "$SCENE" --preset smoke --steps 1000 --eval-views 2 --grid 2x16-16+32,2x32-16+32,4x32-16+32
# The pilot: a tiny candidate on two seeds, a task each (its curve saved at each of 16
# points), the report after. replay_h is read from s_per_step: a timing too.
say "a pilot of one candidate on two seeds through the Slurm plan"
SAVED="$WORK/pilot-slurm/runs/@ID@/curve.json" DONE="$WORK/pilot-slurm/runs/@ID@/result.json" RESUMED="@ID@: resuming at step"
study "$WORK/pilot-slurm" pilot.csv "train_s s_per_step replay_h" \
    pilot --data-root data --candidate lego_100:2x16:8+8:64:320 --seeds 0,1
say "PASS in $(( $(date +%s) - t0 )) s"
