#!/usr/bin/env bash
# A one-node Slurm on this machine, for the scheduler's end-to-end test and for trying
# `emgpipe slurm` without a cluster. Needs root and Debian's slurm-wlm and munge packages
# (`apt-get install slurm-wlm munge`; .ci/run installs them).
#
#   eval "$(scripts/slurm-local.sh start [DIR])"   # prints `export SLURM_CONF=…`
#   scripts/slurm-local.sh stop [DIR]
#
# DIR (default /tmp/emgpipe-slurm) holds slurm.conf, the state and spool folders, the pid and
# log files. The node is this host with its cores and memory; process tracking by /proc
# (proctrack/linuxproc) and no task plugin, so no cgroups or systemd are needed.
set -euo pipefail
action="${1:-start}"
dir="$(realpath -m "${2:-/tmp/emgpipe-slurm}")"
conf="$dir/slurm.conf"

stop() {
  for pidfile in "$dir/slurmd.pid" "$dir/slurmctld.pid" "$dir/munged.pid"; do
    if [[ -f "$pidfile" ]]; then
      kill "$(cat "$pidfile")" 2>/dev/null || true
      rm -f "$pidfile"
    fi
  done
}

if [[ "$action" == stop ]]; then
  stop
  exit 0
fi
if [[ "$action" != start ]]; then
  echo "usage: $0 start|stop [DIR]" >&2
  exit 1
fi
for tool in munged slurmctld slurmd sbatch; do
  command -v "$tool" >/dev/null 2>&1 || {
    echo "$tool is missing: apt-get install slurm-wlm munge" >&2
    exit 1
  }
done
if [[ "$(id -u)" != 0 ]]; then
  echo "$0 starts munged, slurmctld and slurmd, which need root" >&2
  exit 1
fi
stop
mkdir -p "$dir/state" "$dir/spool" "$dir/munge"
host="$(hostname -s)"
cpus="$(nproc)"
# Slurm wants the node's memory in MB and refuses a node that reports less than configured.
memory_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
cat > "$conf" <<CONF
ClusterName=emgpipe-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CryptoType=crypto/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF

# munge: the packaged key; its socket, pid and log under DIR (running as root needs --force).
key=/etc/munge/munge.key
if [[ ! -s "$key" ]]; then
  mkdir -p /etc/munge
  dd if=/dev/urandom of="$key" bs=1024 count=1 status=none
  chmod 400 "$key"
fi
munged --force --key-file="$key" --socket="$dir/munge/munge.socket" \
  --pid-file="$dir/munged.pid" --log-file="$dir/munged.log" --seed-file="$dir/munge/seed"
# Slurm's munge plugin finds the socket through its own option.
echo "AuthInfo=socket=$dir/munge/munge.socket" >> "$conf"

SLURM_CONF="$conf" slurmctld -f "$conf"
SLURM_CONF="$conf" slurmd -f "$conf"
# Wait until the node takes jobs.
for _ in $(seq 1 60); do
  if SLURM_CONF="$conf" sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "export SLURM_CONF=$conf"
    exit 0
  fi
  sleep 0.5
done
echo "slurm did not come up; the logs:" >&2
tail -n 20 "$dir"/*.log >&2 || true
exit 1
