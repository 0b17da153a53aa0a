#!/usr/bin/env bash
# A throw-away one-node SLURM cluster on this machine, for tests/test_slurm.py and for trying
# the workflow's SLURM profile (workflow/profiles/slurm) by hand:
#
#   tools/slurm_cluster.sh start    install (apt-get, once) and start munged, slurmctld, slurmd
#   tools/slurm_cluster.sh status   the daemons' PIDs and `sinfo`
#   tools/slurm_cluster.sh stop     stop the daemons by their PIDs
#
# Needs root (the packages, and slurmd runs jobs as the submitting user) and apt-get.
# Seen working on Debian 12 (bookworm) with Debian's slurm-wlm 22.05.8 (slurmctld, slurmd,
# slurm-client) and munge 0.5.15, no systemd: the daemons are started directly here, with
# their own munge key, config, state, spool, logs and PID files under $SLURM_DIR (default
# /tmp/qdlib-slurm; Debian's packages put a munge key of their own in /etc/munge, unused
# here). The one file outside it: /etc/slurm/slurm.conf, a symlink to $SLURM_DIR/slurm.conf,
# made at start and removed at stop; the script refuses to start where that file is anything
# else, but for such a symlink left by a cluster of this script's that is down. The clients
# need the config there: SLURM_CONF alone is not enough, as the SLURM plugin's job step
# (snakemake-executor-plugin-slurm-jobstep 0.6.1) drops SLURM_CONF from the environment of
# the `srun` it runs inside each job.
#
# The cluster: partition `debug` (the default one) with the single node $(hostname) at
# 127.0.0.1, its CPUs as `slurmd -C` reads them and its memory less a reserve (10 %, at
# least 1 GiB), proctrack/linuxproc, task/none, memory and cores as consumable resources,
# and no accounting (no slurmdbd): `sacct` fails here, so Snakemake's SLURM plugin must be
# told `--slurm-status-command squeue` (see the profile). MinJobAge stays at 300 s, so
# squeue still lists a finished job long enough for the plugin to see it end.
# Every start is clean (slurmctld -c): no jobs survive a stop.
set -euo pipefail

SLURM_DIR=${SLURM_DIR:-/tmp/qdlib-slurm}
CTLD_PORT=${SLURM_CTLD_PORT:-6817}
SLURMD_PORT=${SLURMD_PORT:-6818}
PACKAGES=(slurmctld slurmd slurm-client munge)
CONF=$SLURM_DIR/slurm.conf
ETC_CONF=/etc/slurm/slurm.conf
NODE=$(hostname -s)

die() { echo "slurm_cluster: $*" >&2; exit 1; }

pid_of() { # the PID in a daemon's PID file, if that process is alive
    local file=$SLURM_DIR/run/$1.pid pid
    [[ -s $file ]] || return 1
    pid=$(<"$file")
    kill -0 "$pid" 2>/dev/null || return 1
    echo "$pid"
}

install_packages() {
    local missing=() p
    for p in "${PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' ||
            missing+=("$p")
    done
    ((${#missing[@]} == 0)) && return 0
    [[ $(id -u) == 0 ]] || die "not root: cannot apt-get install ${missing[*]}"
    command -v apt-get >/dev/null || die "no apt-get: cannot install ${missing[*]}"
    echo "slurm_cluster: apt-get install ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    # The package lists may be missing or stale on a fresh machine: update once and retry.
    apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null ||
        { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends \
            "${missing[@]}" >/dev/null; } || die "apt-get install ${missing[*]} failed"
}

write_config() {
    local hw cpus sockets cores threads mem reserve
    hw=$(slurmd -C | head -1)   # NodeName=... CPUs=2 ... RealMemory=24105
    field() { sed -n "s/.*\b$1=\([0-9]*\).*/\1/p" <<<"$hw"; }
    cpus=$(field CPUs) sockets=$(field SocketsPerBoard) cores=$(field CoresPerSocket)
    threads=$(field ThreadsPerCore) mem=$(field RealMemory)
    reserve=$((mem / 10 > 1024 ? mem / 10 : 1024))
    cat >"$CONF" <<EOF
# Written by tools/slurm_cluster.sh: a one-node test cluster. Edits are lost at the next start.
ClusterName=qdlib
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$SLURM_DIR/munge/munge.socket
StateSaveLocation=$SLURM_DIR/state
SlurmdSpoolDir=$SLURM_DIR/spool
SlurmctldPidFile=$SLURM_DIR/run/slurmctld.pid
SlurmdPidFile=$SLURM_DIR/run/slurmd.pid
SlurmctldLogFile=$SLURM_DIR/log/slurmctld.log
SlurmdLogFile=$SLURM_DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MinJobAge=300
ReturnToService=2
SlurmdTimeout=300
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus SocketsPerBoard=$sockets CoresPerSocket=$cores ThreadsPerCore=$threads RealMemory=$((mem - reserve)) State=UNKNOWN
PartitionName=debug Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_for() { # wait_for SECONDS DESCRIPTION COMMAND...: until COMMAND succeeds, or fail
    local deadline=$((SECONDS + $1)) what=$2
    shift 2
    until "$@" >/dev/null 2>&1; do
        if ((SECONDS >= deadline)); then
            echo "slurm_cluster: timed out waiting for $what (logs: $SLURM_DIR/log)" >&2
            return 1
        fi
        sleep 0.2
    done
}

our_etc_conf() { [[ -L $ETC_CONF && $(readlink "$ETC_CONF") == "$CONF" ]]; }

stale_etc_conf() { # a symlink left by this script for a cluster (another SLURM_DIR) now down
    local target pidfile
    [[ -L $ETC_CONF ]] || return 1
    target=$(readlink "$ETC_CONF")
    [[ -e $target ]] || return 0
    head -1 "$target" | grep -q '^# Written by tools/slurm_cluster.sh' || return 1
    pidfile=$(dirname "$target")/run/slurmctld.pid
    ! { [[ -s $pidfile ]] && kill -0 "$(<"$pidfile")" 2>/dev/null; }
}

node_idle() { sinfo -h -N -n "$NODE" -o %t | grep -qx idle; }

start() {
    install_packages
    [[ $(id -u) == 0 ]] || die "not root: slurmd must run as root"
    mkdir -p "$SLURM_DIR"/{munge,state,spool,log,run}
    chmod 755 "$SLURM_DIR/munge"   # munged: not writable by others; clients need x
    unset SLURM_CONF
    if ! pid_of munged >/dev/null; then
        [[ -s $SLURM_DIR/munge/munge.key ]] ||
            mungekey --create --keyfile="$SLURM_DIR/munge/munge.key"
        chmod 600 "$SLURM_DIR/munge/munge.key"
        munged --force --key-file="$SLURM_DIR/munge/munge.key" \
            --socket="$SLURM_DIR/munge/munge.socket" --pid-file="$SLURM_DIR/run/munged.pid" \
            --log-file="$SLURM_DIR/log/munged.log" --seed-file="$SLURM_DIR/munge/munged.seed"
        wait_for 10 munged pid_of munged || exit 1
    fi
    if ! pid_of slurmctld >/dev/null; then
        write_config
        if [[ -e $ETC_CONF || -L $ETC_CONF ]] && ! our_etc_conf && ! stale_etc_conf; then
            die "$ETC_CONF exists and is not this script's symlink: not touching it"
        fi
        mkdir -p "$(dirname "$ETC_CONF")"
        ln -sfn "$CONF" "$ETC_CONF"
        rm -rf "${SLURM_DIR:?}"/state/* "${SLURM_DIR:?}"/spool/*
        slurmctld -c -f "$CONF"
        wait_for 30 slurmctld scontrol ping || exit 1
    fi
    if ! pid_of slurmd >/dev/null; then
        slurmd -f "$CONF"
        wait_for 30 slurmd pid_of slurmd || exit 1
    fi
    wait_for 60 "node $NODE idle" node_idle || exit 1
    echo "slurm_cluster: up in $SLURM_DIR ($ETC_CONF -> $CONF)"
    sinfo
}

no_running_jobs() { [[ -z $(squeue -h -t RUNNING,COMPLETING -o %A) ]]; }

stop() {
    local name pid n jobs
    # A throw-away cluster: cancel whatever is still queued or running (slurmd kills the
    # jobs' processes, so before it stops), giving the jobs 30 s to go.
    if pid_of slurmctld >/dev/null && pid_of slurmd >/dev/null && our_etc_conf; then
        jobs=$(squeue -h -o %A 2>/dev/null || true)
        if [[ -n $jobs ]]; then
            echo "slurm_cluster: cancelling jobs" $jobs
            # shellcheck disable=SC2086
            scancel $jobs || true
            wait_for 30 "the cancelled jobs to end" no_running_jobs || true
        fi
    fi
    for name in slurmd slurmctld munged; do
        pid=$(pid_of "$name") || continue
        kill -TERM "$pid"
        for ((n = 0; n < 100; n++)); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        if kill -0 "$pid" 2>/dev/null; then
            echo "slurm_cluster: $name ($pid) ignored SIGTERM for 10 s: SIGKILL" >&2
            kill -KILL "$pid"
        fi
        rm -f "$SLURM_DIR/run/$name.pid"
        echo "slurm_cluster: stopped $name ($pid)"
    done
    if our_etc_conf; then rm -f "$ETC_CONF"; fi
}

status() {
    local name pid up=0
    for name in munged slurmctld slurmd; do
        if pid=$(pid_of "$name"); then echo "$name: running ($pid)"; up=$((up + 1))
        else echo "$name: stopped"; fi
    done
    ((up == 3)) || return 1
    sinfo
}

case ${1:-} in
    start) start ;;
    stop) stop ;;
    status) status ;;
    *) echo "usage: $0 start|stop|status  (folder: \$SLURM_DIR, now $SLURM_DIR)" >&2; exit 2 ;;
esac
