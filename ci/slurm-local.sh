#!/usr/bin/env bash
# A single-node Slurm cluster on localhost without systemd, for the Slurm test in CI.
#
#   ci/slurm-local.sh start   # install (if needed), configure and start munged, slurmctld, slurmd
#   ci/slurm-local.sh stop    # stop the daemons this script started, by their pid files
#
# Needs root (Debian 12: Slurm 22.05). It writes /etc/slurm/slurm.conf, but refuses to replace
# one it did not write; state, spool, pid and log files live under $SLURM_CI_DIR
# (default /tmp/flexsweep-slurm), which `start` empties first.
set -euo pipefail

SLURM_CI_DIR=${SLURM_CI_DIR:-/tmp/flexsweep-slurm}
CONF=/etc/slurm/slurm.conf
MARK="# written by flexsweep ci/slurm-local.sh"
MUNGE_PID=/run/munge/munged.pid
START_TIMEOUT_S=${SLURM_CI_START_TIMEOUT_S:-60}

log() { echo "slurm-local: $*" >&2; }
die() { log "error: $*"; exit 1; }

apt_install() {
    local apt=(apt-get install -y -o DPkg::Lock::Timeout=120 --no-install-recommends "$@")
    DEBIAN_FRONTEND=noninteractive "${apt[@]}" \
        || { apt-get update -o DPkg::Lock::Timeout=120 \
             && DEBIAN_FRONTEND=noninteractive "${apt[@]}"; }
}

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v sbatch >/dev/null && [ -x /usr/sbin/munged ]; then
        return
    fi
    log "installing slurmctld slurmd slurm-client munge"
    apt_install slurmctld slurmd slurm-client munge
}

start_munge() {
    # A munged that already answers (a developer's machine) is used as it is, and not stopped.
    if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
        log "munged already running"
        return
    fi
    if [ ! -s /etc/munge/munge.key ]; then
        install -d -o munge -g munge -m 0700 /etc/munge
        if command -v mungekey >/dev/null; then
            mungekey --create --keyfile=/etc/munge/munge.key
        else
            dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
        fi
    fi
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
    install -d -o munge -g munge -m 0755 /run/munge
    install -d -o munge -g munge -m 0700 /var/log/munge /var/lib/munge
    runuser -u munge -- /usr/sbin/munged
    # The pid file records that this script started it, for `stop`.
    cp "$MUNGE_PID" "$SLURM_CI_DIR/munged.pid"
}

write_conf() {
    if [ -e "$CONF" ] && ! grep -qxF "$MARK" "$CONF"; then
        die "$CONF exists and was not written by this script; not replacing it"
    fi
    install -d /etc/slurm
    cat >"$CONF" <<EOF
$MARK
ClusterName=ci
SlurmctldHost=localhost
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=$SLURM_CI_DIR/state
SlurmdSpoolDir=$SLURM_CI_DIR/spool
SlurmctldPidFile=$SLURM_CI_DIR/slurmctld.pid
SlurmdPidFile=$SLURM_CI_DIR/slurmd.pid
SlurmctldLogFile=$SLURM_CI_DIR/log/slurmctld.log
SlurmdLogFile=$SLURM_CI_DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
MailProg=/bin/true
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
NodeName=localhost CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
}

# Whether the process in pid file $1 is alive.
alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

show_logs() {
    for f in "$SLURM_CI_DIR"/log/*.log; do
        [ -e "$f" ] || continue
        log "--- $f"
        tail -n 30 "$f" >&2
    done
}

start() {
    [ "$(id -u)" -eq 0 ] || die "must run as root (it installs packages and starts daemons)"
    local t0=$SECONDS
    install_packages
    log "packages ready after $((SECONDS - t0)) s"
    stop_daemons quiet
    rm -rf "$SLURM_CI_DIR"
    mkdir -p "$SLURM_CI_DIR"/{state,spool,log}
    start_munge
    write_conf
    slurmctld
    slurmd -N localhost
    local deadline=$((SECONDS + START_TIMEOUT_S)) state=""
    while [ $SECONDS -lt $deadline ]; do
        state=$(sinfo -h -o %T 2>/dev/null || true)
        if [ "$state" = idle ]; then
            log "cluster up: node localhost idle, $(nproc) CPUs, partition debug," \
                "$((SECONDS - t0)) s after start"
            return
        fi
        sleep 1
    done
    log "node state after ${START_TIMEOUT_S} s: '${state}'"
    show_logs
    stop_daemons
    die "the cluster did not come up"
}

# Stop slurmd, slurmctld and (if this script started it) munged by their pid files.
stop_daemons() {
    local quiet=${1:-} name pidfile pid
    for name in slurmd slurmctld munged; do
        pidfile="$SLURM_CI_DIR/$name.pid"
        if ! alive "$pidfile"; then
            continue
        fi
        pid=$(cat "$pidfile")
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 1 50); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.2
        done
        if kill -0 "$pid" 2>/dev/null; then
            kill -9 "$pid" 2>/dev/null || true
        fi
        [ -n "$quiet" ] || log "stopped $name (pid $pid)"
        rm -f "$pidfile"
    done
}

case "${1:-}" in
start) start ;;
stop) stop_daemons ;;
*)
    echo "usage: $0 start|stop" >&2
    exit 2
    ;;
esac
