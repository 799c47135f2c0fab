#!/usr/bin/env bash
# A real Slurm cluster of one node on localhost, for the tests that submit the generated
# job scripts (scripts/slurm_trial.sh).
#
#   scripts/slurm_cluster.sh run CMD [ARGS...]   start the cluster, run CMD with SLURM_CONF
#                                                set, stop the cluster whatever CMD's outcome;
#                                                exits with CMD's status
#   scripts/slurm_cluster.sh start | stop        the two halves, for a shell session
#                                                (then `export SLURM_CONF=$STATE/slurm.conf`)
#
# Installs slurmctld, slurmd, the client commands and munge from Debian's packages when they
# are absent (needs root). The controller and the node listen on 127.0.0.1 only; the node
# gets this machine's CPUs and memory. Everything it writes (config, state, logs) is under
# STATE (default /tmp/cfp-slurm), so it touches no system configuration.
set -euo pipefail

STATE=${STATE:-/tmp/cfp-slurm}
CONF=$STATE/slurm.conf
NODE=$(hostname -s)

log() { echo "slurm_cluster: $*" >&2; }
T0=$(date +%s)

install() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null \
        && command -v munged >/dev/null; then
        return
    fi
    if [ "$(id -u)" != 0 ]; then
        log "slurmctld, slurmd, sbatch or munged is missing and installing them needs root"
        exit 1
    fi
    log "installing slurmctld slurmd slurm-client munge"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null || log "apt-get update failed; trying the install anyway"
    apt-get install -y -qq slurmctld slurmd slurm-client munge >/dev/null
}

write_conf() {
    rm -rf "$STATE"
    mkdir -p "$STATE"/{ctld,d,log}
    local cpus mem
    cpus=$(nproc)
    # RealMemory in MiB, a little under what the machine has so slurmd does not drain the node.
    mem=$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)
    cat >"$CONF" <<EOF
# Written by scripts/slurm_cluster.sh: one node, controller and node on localhost.
ClusterName=cfp
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=6817
SlurmdPort=6818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/log/slurmctld.log
SlurmdLogFile=$STATE/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=1,sched_interval=1
MessageTimeout=30
KillWait=10
MinJobAge=600
JobRequeue=1
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=cfp Nodes=$NODE Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
}

start() {
    install
    stop_daemons quiet
    write_conf
    export SLURM_CONF=$CONF
    if ! pgrep -x munged >/dev/null; then
        mkdir -p /run/munge /var/log/munge /var/lib/munge
        if id munge >/dev/null 2>&1; then
            chown munge:munge /run/munge /var/log/munge /var/lib/munge /etc/munge /etc/munge/munge.key 2>/dev/null || true
            runuser -u munge -- /usr/sbin/munged
        else
            /usr/sbin/munged --force
        fi
    fi
    munge -n | unmunge >/dev/null || { log "munge does not authenticate"; exit 1; }
    slurmctld -c -f "$CONF"
    slurmd -c -f "$CONF" -N "$NODE"
    local i
    for i in $(seq 1 60); do
        if sinfo -h -N -o '%T' 2>/dev/null | grep -qx idle; then
            log "node $NODE idle ($(nproc) CPUs) $(( $(date +%s) - T0 )) s after this script began (install included); SLURM_CONF=$CONF"
            return
        fi
        sleep 1
    done
    log "the node never became idle:"
    sinfo -N -l >&2 || true
    tail -n 20 "$STATE"/log/*.log >&2 || true
    exit 1
}

# Stops the daemons this script started (found by their pid files); munged is left running.
stop_daemons() {
    local f pid
    for f in "$STATE/slurmd.pid" "$STATE/slurmctld.pid"; do
        [ -f "$f" ] || continue
        pid=$(cat "$f")
        if kill "$pid" 2>/dev/null; then
            for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
            kill -9 "$pid" 2>/dev/null || true
        fi
        rm -f "$f"
    done
    [ "${1:-}" = quiet ] || log "stopped"
}

case "${1:-}" in
    start) start ;;
    stop) stop_daemons ;;
    run)
        shift
        [ $# -gt 0 ] || { log "run needs a command"; exit 2; }
        trap stop_daemons EXIT
        start
        export SLURM_CONF=$CONF
        set +e
        "$@"
        rc=$?
        set -e
        exit $rc
        ;;
    *)
        echo "usage: $0 start | stop | run CMD [ARGS...]" >&2
        exit 2
        ;;
esac
