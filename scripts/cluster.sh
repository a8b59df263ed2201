#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for `make test-cluster` (docs/campaign.md).
#
#   scripts/cluster.sh start   install Slurm and munge (Debian's packages) if missing, and
#                              start munged (unless one answers), slurmctld and slurmd
#   scripts/cluster.sh stop    stop what `start` started
#   scripts/cluster.sh test    start; fly CAMPAIGN (default campaigns/monte-carlo.toml)
#                              through the local engine and through sbatch; check that both
#                              give the same results.json and nav.csv byte for byte; build the
#                              range world as 4 x 4 tile jobs here and through sbatch and check
#                              the tile packages and index are the same bytes; stop
#                              (JOBS_PER_TASK jobs to an array task, default 4: the demo
#                              approach's jobs take 1-4 s, and Slurm spends about 3 s on
#                              each task's allocation here)
#
# The cluster's configuration, state and logs live in build/cluster; it listens on ports
# 16817/16818 so that it never meets a real cluster's daemons on the default ones. Slurm's
# daemons run as root here (SlurmUser=root), as a one-node test cluster may.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
CLUSTER="$ROOT/build/cluster"
export SLURM_CONF="$CLUSTER/slurm.conf"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
VANSPR="$ROOT/target/release/vanspr"
VWORLD="$ROOT/target/release/vworld"
CAMPAIGN="${CAMPAIGN:-campaigns/monte-carlo.toml}"

sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi

install() {
  local missing=()
  for p in slurmctld slurmd slurm-client munge; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "cluster: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
}

write_config() {
  local host cpus mem
  host="$(hostname -s)"
  cpus="$(nproc)"
  mem="$(awk '/MemTotal/ { print int($2 / 1024 * 0.9) }' /proc/meminfo)"
  mkdir -p "$CLUSTER/state" "$CLUSTER/spool" "$CLUSTER/log"
  cat > "$CLUSTER/slurm.conf" <<EOF
# Written by scripts/cluster.sh: a one-node test cluster.
ClusterName=vanspr-test
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$CLUSTER/state
SlurmdSpoolDir=$CLUSTER/spool
SlurmctldPidFile=$CLUSTER/slurmctld.pid
SlurmdPidFile=$CLUSTER/slurmd.pid
SlurmctldLogFile=$CLUSTER/log/slurmctld.log
SlurmdLogFile=$CLUSTER/log/slurmd.log
# No cgroups in a container: track processes by their parent, bind no tasks.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

start() {
  install
  write_config
  if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    if [ ! -s /etc/munge/munge.key ]; then
      $sudo mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null \
        || $sudo dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
      $sudo chmod 400 /etc/munge/munge.key
    fi
    $sudo mkdir -p /run/munge
    $sudo munged --force 2>/dev/null
    touch "$CLUSTER/munged.ours"
  fi
  $sudo env SLURM_CONF="$SLURM_CONF" slurmctld -c
  $sudo env SLURM_CONF="$SLURM_CONF" slurmd -c
  for _ in $(seq 60); do
    if sinfo -h -o %T 2>/dev/null | grep -qx idle; then
      echo "cluster: one node up ($(hostname -s), $(nproc) CPUs), config $SLURM_CONF"
      return 0
    fi
    sleep 1
  done
  echo "cluster: the node did not come up; logs in $CLUSTER/log" >&2
  tail -5 "$CLUSTER/log/slurmctld.log" "$CLUSTER/log/slurmd.log" >&2 || true
  return 1
}

stop() {
  scancel --partition=test 2>/dev/null || true
  for daemon in slurmd slurmctld; do
    if [ -s "$CLUSTER/$daemon.pid" ]; then
      $sudo kill "$(cat "$CLUSTER/$daemon.pid")" 2>/dev/null || true
      rm -f "$CLUSTER/$daemon.pid"
    fi
  done
  if [ -e "$CLUSTER/munged.ours" ]; then
    $sudo pkill -x munged 2>/dev/null || true
    rm -f "$CLUSTER/munged.ours"
  fi
  echo "cluster: stopped"
}

compare() {
  local a="$1" b="$2" differ=0
  cmp "$a/results.json" "$b/results.json" || differ=1
  for nav in "$a"/jobs/*/fly/nav.csv; do
    local other="$b/${nav#"$a"/}"
    cmp -s "$nav" "$other" || { echo "cluster: $nav and $other differ" >&2; differ=1; }
  done
  return $differ
}

test_cluster() {
  trap stop EXIT
  start
  local local_dir="$CLUSTER/campaign-local" slurm_dir="$CLUSTER/campaign-slurm"
  rm -rf "$local_dir" "$slurm_dir"
  local t0 t1 t2
  t0=$(date +%s)
  "$VANSPR" campaign run "$CAMPAIGN" --dir "$local_dir" --engine local > "$CLUSTER/local.txt"
  t1=$(date +%s)
  "$VANSPR" campaign run "$CAMPAIGN" --dir "$slurm_dir" --engine slurm --wait \
    --slurm-limit "$(nproc)" --slurm-cpus 1 --slurm-mem 2G --slurm-time 30:00 \
    --slurm-jobs-per-task "${JOBS_PER_TASK:-4}"
  t2=$(date +%s)
  "$VANSPR" campaign status "$slurm_dir"
  local jobs
  jobs=$(grep -c '"index"' "$local_dir/plan.json")
  if ! compare "$local_dir" "$slurm_dir"; then
    echo "cluster: FAIL: the engines' results differ" >&2
    return 1
  fi
  echo "cluster: PASS: $CAMPAIGN, $jobs jobs: local engine $((t1 - t0)) s, Slurm $((t2 - t1)) s; results.json and every nav.csv the same byte for byte"

  local tiles_local="$CLUSTER/tiles-local" tiles_slurm="$CLUSTER/tiles-slurm" t3 t4 t5 differ=0
  rm -rf "$tiles_local" "$tiles_slurm"
  t3=$(date +%s)
  "$VWORLD" build "$ROOT/worlds/range/range.toml" --tiles 4 -o "$tiles_local" --quiet
  t4=$(date +%s)
  "$VWORLD" build "$ROOT/worlds/range/range.toml" --tiles 4 -o "$tiles_slurm" --engine slurm \
    --wait --slurm-limit "$(nproc)" --slurm-cpus 1 --slurm-mem 2G --slurm-time 30:00
  t5=$(date +%s)
  for f in "$tiles_local"/*.vw "$tiles_local"/*.vwi; do
    cmp "$f" "$tiles_slurm/$(basename "$f")" || differ=1
  done
  if [ "$differ" -ne 0 ]; then
    echo "cluster: FAIL: the tiled world built through sbatch differs from the local build" >&2
    return 1
  fi
  echo "cluster: PASS: the range world as 16 tile jobs: here $((t4 - t3)) s, Slurm $((t5 - t4)) s; every tile package and the index the same bytes"
}

case "${1:-test}" in
  start) start ;;
  stop) stop ;;
  test) test_cluster ;;
  *) echo "usage: $0 start|stop|test" >&2; exit 2 ;;
esac
