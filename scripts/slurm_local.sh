#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, from Debian's packages, for running the workflow through
# `--profile profiles/slurm` (tests/workflow/test_slurm.py, `python -m pytest -m slurm`):
#
#   bash scripts/slurm_local.sh          # as root; idempotent: a second run finds it up and says so
#
# What it does, each step skipped when already done:
#   1. apt-get installs slurmctld, slurmd, slurm-client, slurmdbd, munge and mariadb-server;
#   2. pip installs the Snakemake SLURM executor plugin (pyproject's `slurm` extra) into the python
#      on PATH (or $PYTHON), unless it imports already;
#   3. writes /etc/slurm/slurm.conf sized from this machine (hostname, nproc, MemTotal of
#      /proc/meminfo) with one partition `local` (the default one) and /etc/slurm/slurmdbd.conf;
#   4. starts munged, MariaDB, slurmdbd, slurmctld and slurmd directly (no systemd: a container);
#   5. waits until `sinfo` shows the node idle.
#
# Accounting (slurmdbd on MariaDB) is there because the executor plugin asks `sacct` for the state
# of its jobs (its default status command wherever `sacct` is installed, and sacct is part of
# slurm-client) and for the reason a job failed; without a database sacct only answers
# "Slurm accounting storage is disabled". No account has to be given: AccountingStorageEnforce is
# unset, so sbatch without -A is accepted (the profile's empty slurm_account).
# Container settings: proctrack/linuxproc, task/none, jobacct_gather/linux (no cgroups), all
# daemons as root. Logs: /var/log/slurm/. It stops nothing that is up, unless the generated
# slurm.conf changed (then slurmctld and slurmd are restarted to read it).
set -euo pipefail

say() { echo "slurm_local: $*"; }
die() { echo "slurm_local: ERROR: $*" >&2; exit 1; }

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PYTHON=${PYTHON:-python}
CLUSTER=local
PARTITION=local
[ "$(id -u)" = 0 ] || die "run as root (it installs packages and starts daemons)"

# -- 1. packages
PKGS=(slurmctld slurmd slurm-client slurmdbd munge mariadb-server)
missing=()
for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    say "installing ${missing[*]} (apt-get)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
    say "packages present: $(dpkg-query -W -f='${Package} ${Version}\n' slurmctld | tr '\n' ' ')and the rest"
fi

# -- 2. the executor plugin (the `slurm` extra of pyproject.toml)
PLUGIN=$(sed -n 's/^slurm = \["\([^"]*\)"\]/\1/p' "$ROOT/pyproject.toml")
if "$PYTHON" -c "import snakemake_executor_plugin_slurm" 2>/dev/null; then
    say "executor plugin present: $("$PYTHON" -m pip show snakemake-executor-plugin-slurm 2>/dev/null | sed -n 's/^Version: //p')"
else
    say "pip installing '${PLUGIN:-snakemake-executor-plugin-slurm}' into $("$PYTHON" -c 'import sys; print(sys.executable)')"
    "$PYTHON" -m pip install -q --root-user-action=ignore "${PLUGIN:-snakemake-executor-plugin-slurm}"
fi

# -- 3. configuration, sized from this machine
HOST=$(hostname -s)
NCPU=$(nproc)
MEM_MB=$(awk '/^MemTotal:/ {print int($2 / 1024)}' /proc/meminfo)
# what slurmd itself measures can be a little under MemTotal: leave 2 % (a node configured with more
# memory than slurmd finds is drained)
REAL_MB=$(( MEM_MB * 98 / 100 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/slurm
new=$(mktemp)
cat > "$new" <<EOF
# written by scripts/slurm_local.sh: a one-node cluster on $HOST ($NCPU CPUs, $MEM_MB MB)
ClusterName=$CLUSTER
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
# no cgroups in a container
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/linux
MpiDefault=none
SchedulerType=sched/backfill
# cores and memory are consumable: a job asking for more than the node has is rejected at sbatch
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
# sacct shows each job's --comment (the plugin's rule_<rule>_wildcards_<values>)
AccountingStoreFlags=job_comment
JobCompType=jobcomp/none
ReturnToService=2
# finished jobs stay in squeue for 5 minutes (the plugin's squeue status command needs >= 2)
MinJobAge=300
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$NCPU RealMemory=$REAL_MB State=UNKNOWN
PartitionName=$PARTITION Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
conf_changed=0
if ! cmp -s "$new" /etc/slurm/slurm.conf; then
    [ -e /etc/slurm/slurm.conf ] && conf_changed=1
    mv "$new" /etc/slurm/slurm.conf
    chmod 644 /etc/slurm/slurm.conf
    say "wrote /etc/slurm/slurm.conf: node $HOST, CPUs=$NCPU, RealMemory=$REAL_MB MB, partition $PARTITION (default)"
else
    rm -f "$new"
    say "/etc/slurm/slurm.conf up to date (node $HOST, CPUs=$NCPU, RealMemory=$REAL_MB MB)"
fi
cat > /etc/slurm/slurmdbd.conf <<EOF
# written by scripts/slurm_local.sh: accounting in the local MariaDB (user root over its unix socket)
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
LogFile=/var/log/slurm/slurmdbd.log
PidFile=/run/slurm/slurmdbd.pid
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=root
StorageLoc=slurm_acct_db
EOF
chmod 600 /etc/slurm/slurmdbd.conf

running() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
wait_for() {  # wait_for SECONDS WHAT COMMAND...
    local n=$1 what=$2; shift 2
    for _ in $(seq "$n"); do "$@" >/dev/null 2>&1 && return 0; sleep 1; done
    die "$what did not come up in $n s (see /var/log/slurm/, /var/log/munge/, /var/log/mysql/)"
}

# -- 4. daemons
# munge: a key (the package makes one; made here if not), munged as its own user
if [ ! -s /etc/munge/munge.key ]; then
    mungekey --create --keyfile /etc/munge/munge.key
    chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
    say "created the munge key"
fi
mkdir -p /run/munge && chown munge:munge /run/munge
if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    say "munged running"
else
    runuser -u munge -- /usr/sbin/munged
    wait_for 20 munged sh -c 'munge -n | unmunge'
    say "started munged"
fi

# MariaDB for slurmdbd
mkdir -p /run/mysqld /var/log/mysql && chown mysql:mysql /run/mysqld /var/log/mysql
if mariadb-admin ping >/dev/null 2>&1; then
    say "MariaDB running"
else
    [ -d /var/lib/mysql/mysql ] || mariadb-install-db --user=mysql --datadir=/var/lib/mysql >/dev/null
    setsid nohup /usr/sbin/mariadbd --user=mysql >/var/log/mysql/mariadbd.out 2>&1 < /dev/null &
    wait_for 60 MariaDB mariadb-admin ping
    say "started MariaDB"
fi

if running /run/slurm/slurmdbd.pid; then
    say "slurmdbd running"
else
    slurmdbd
    wait_for 60 slurmdbd sacctmgr -n list cluster
    say "started slurmdbd"
fi
if [ -z "$(sacctmgr -n -P list cluster format=cluster | grep -x "$CLUSTER")" ]; then
    sacctmgr -i -Q add cluster "$CLUSTER" >/dev/null
    say "registered cluster $CLUSTER in the accounting database"
fi

restart() {  # restart PIDFILE NAME: stop a daemon of ours (by its pid file) to read a new slurm.conf
    local pid; pid=$(cat "$1")
    kill "$pid"
    for _ in $(seq 30); do kill -0 "$pid" 2>/dev/null || return 0; sleep 1; done
    die "$2 (pid $pid) did not stop"
}
for d in slurmctld slurmd; do
    if running "/run/slurm/$d.pid" && [ $conf_changed = 1 ]; then
        restart "/run/slurm/$d.pid" $d
        say "stopped $d (slurm.conf changed)"
    fi
    if running "/run/slurm/$d.pid"; then
        say "$d running"
    else
        $d
        say "started $d"
        [ $d = slurmctld ] && wait_for 60 slurmctld scontrol ping
    fi
done

# -- 5. the node idle
state() { sinfo -h -N -n "$HOST" -o %T 2>/dev/null | head -1; }
for i in $(seq 60); do
    s=$(state)
    case "$s" in
        idle|mixed|allocated) break ;;
        down*|drain*|drained*)
            # a node left down by an earlier run (a restart, a lost slurmd): back into service
            scontrol update nodename="$HOST" state=resume 2>/dev/null || true ;;
    esac
    sleep 1
done
case "$(state)" in
    idle|mixed|allocated) ;;
    *) die "node $HOST is '$(state)' after 60 s: $(scontrol show node "$HOST" | grep -i reason)" ;;
esac
sinfo
say "SLURM up: cluster $CLUSTER, partition $PARTITION, node $HOST $(state)"
