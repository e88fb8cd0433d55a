#!/usr/bin/env bash
# A single-node SLURM cluster on this host, for trying the workflow's SLURM profile for real:
#   bash workflow/scripts/slurm_local.sh start    # munged + slurmctld + slurmd, waits for an idle node
#   bash workflow/scripts/slurm_local.sh status   # sinfo / squeue
#   bash workflow/scripts/slurm_local.sh stop     # shuts everything down that `start` started
#   bash workflow/scripts/slurm_local.sh install  # Debian's slurmctld, slurmd, slurm-client, munge
#   bash workflow/scripts/slurm_local.sh profile  # the project's SLURM profile sized for this node
# Runs as root (it starts the daemons). Everything lives in $SPLATRL_SLURM_DIR (default
# /tmp/splatrl-slurm): slurm.conf, state, spool, logs, and the job-completion log that lists every
# job the cluster ran. Clients find the cluster through SLURM_CONF: `start` prints the export line,
# `env` prints it alone (eval "$(bash workflow/scripts/slurm_local.sh env)"); job steps inside a
# job read /etc/slurm/slurm.conf, which `start` links to it when the host has none (`stop` unlinks).
#
# Choices: one node with this host's real CPUs and memory, one partition (`local`), no cgroups
# (proctrack/linuxproc, task/none: containers rarely delegate cgroups), no accounting database
# (accounting_storage/none). Job status therefore comes from squeue, which keeps finished jobs for
# MinJobAge (here 3600 s, well above the 120 s the Snakemake plugin asks for); the profile's
# `slurm-status-command: squeue` of the derived profile (`profile`) selects it. Accounting
# (slurmdbd + MariaDB) would add a database server to start and stop for no gain on one node.
set -euo pipefail

DIR="${SPLATRL_SLURM_DIR:-/tmp/splatrl-slurm}"
CONF="$DIR/slurm.conf"
HOST="$(hostname -s)"

need_root() { [ "$(id -u)" -eq 0 ] || { echo "slurm_local: $1 needs root (it starts daemons)" >&2; exit 1; }; }

have_slurm() { command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null && command -v sinfo >/dev/null; }

install() {
  need_root install
  have_slurm && { echo "slurm_local: SLURM and munge already installed"; return; }
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null 2>&1 || {
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
  }
  echo "slurm_local: installed $(slurmctld -V)"
}

write_conf() {
  local cpus mem
  cpus="$(nproc)"
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))  # MB, 10 % left to the host
  mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
  cat > "$CONF" <<EOF
# written by workflow/scripts/slurm_local.sh: a single-node cluster on $HOST
ClusterName=splatrl-local
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmctldPort=${SPLATRL_SLURMCTLD_PORT:-6817}
SlurmdPort=${SPLATRL_SLURMD_PORT:-6818}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MinJobAge=3600
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$DIR/log/jobcomp.log
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$HOST CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
  if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    return  # a munged already answers
  fi
  [ -s /etc/munge/munge.key ] || { dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none; }
  chown munge:munge /etc/munge/munge.key 2>/dev/null || true
  chmod 400 /etc/munge/munge.key
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
  if id munge >/dev/null 2>&1; then
    runuser -u munge -- /usr/sbin/munged
  else
    /usr/sbin/munged --force
  fi
  touch "$DIR/started-munge"
}

wait_idle() {
  local i state
  for i in $(seq 1 60); do
    state="$(SLURM_CONF="$CONF" sinfo -h -n "$HOST" -o %T 2>/dev/null || true)"
    case "$state" in
      idle*|mixed*|allocated*) echo "slurm_local: node $HOST $state"; return 0 ;;
      *drain*|*down*) SLURM_CONF="$CONF" scontrol update nodename="$HOST" state=resume >/dev/null 2>&1 || true ;;
    esac
    sleep 1
  done
  echo "slurm_local: the node did not become idle in 60 s (logs: $DIR/log)" >&2
  tail -5 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
  return 1
}

start() {
  need_root start
  have_slurm || { echo "slurm_local: SLURM is not installed (bash $0 install)" >&2; exit 1; }
  if [ -f "$DIR/slurmctld.pid" ] && kill -0 "$(cat "$DIR/slurmctld.pid")" 2>/dev/null; then
    echo "slurm_local: already running ($CONF)"
  else
    write_conf
    # Job steps (srun inside a batch job) look for /etc/slurm/slurm.conf whatever SLURM_CONF the
    # submitter had: link it to this cluster's config unless the host has a config of its own.
    if [ ! -e /etc/slurm/slurm.conf ] || grep -q "written by workflow/scripts/slurm_local.sh" /etc/slurm/slurm.conf 2>/dev/null; then
      mkdir -p /etc/slurm
      ln -sfn "$CONF" /etc/slurm/slurm.conf
      touch "$DIR/linked-conf"
    fi
    start_munge
    SLURM_CONF="$CONF" /usr/sbin/slurmctld -c -i
    SLURM_CONF="$CONF" /usr/sbin/slurmd -c
  fi
  wait_idle
  echo "export SLURM_CONF=$CONF"
}

stop() {
  need_root stop
  if [ -f "$CONF" ]; then
    SLURM_CONF="$CONF" scontrol shutdown >/dev/null 2>&1 || true
  fi
  local f pid i
  for f in "$DIR/slurmd.pid" "$DIR/slurmctld.pid"; do
    [ -f "$f" ] || continue
    pid="$(cat "$f")"
    for i in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.5; done
    kill "$pid" 2>/dev/null || true
    rm -f "$f"
  done
  if [ -f "$DIR/linked-conf" ]; then
    [ "$(readlink /etc/slurm/slurm.conf)" = "$CONF" ] && rm -f /etc/slurm/slurm.conf
    rm -f "$DIR/linked-conf"
  fi
  if [ -f "$DIR/started-munge" ]; then
    pkill -x munged 2>/dev/null || true
    rm -f "$DIR/started-munge"
  fi
  echo "slurm_local: stopped"
}

profile() {
  # The project's SLURM profile sized for this node: cpus_per_task and threads at most its CPUs,
  # mem_mb at most its memory, no GPU requests (this node has no gres), partition `local`, status
  # by squeue (no accounting database), a short latency-wait (one filesystem). Written to
  # $DIR/profile/config.yaml; the resources table itself stays in workflow/profiles/slurm.
  local root py
  root="$(cd "$(dirname "$0")/../.." && pwd)"
  py="${PYTHON:-$root/.venv/bin/python}"
  [ -x "$py" ] || py=python3
  mkdir -p "$DIR/profile"
  "$py" - "$root/workflow/profiles/slurm/config.yaml" "$DIR/profile/config.yaml" "$(nproc)" \
    "$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))" <<'PY'
import sys, yaml
src, dst, cpus, mem = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
prof = yaml.safe_load(open(src))
def fit(res):
    res = dict(res)
    if "cpus_per_task" in res:
        res["cpus_per_task"] = min(int(res["cpus_per_task"]), cpus)
    if "mem_mb" in res:
        res["mem_mb"] = min(int(res["mem_mb"]), mem // 2)  # two jobs side by side
    res.pop("slurm_extra", None)  # --gres=gpu:1: this node has no GPU
    return res
prof["default-resources"] = {**fit(prof.get("default-resources") or {}), "slurm_partition": "local"}
prof["set-resources"] = {rule: fit(res) for rule, res in (prof.get("set-resources") or {}).items()}
prof["set-threads"] = {rule: min(int(n), cpus) for rule, n in (prof.get("set-threads") or {}).items()}
prof["slurm-status-command"] = "squeue"
prof["latency-wait"] = 5
# The plugin polls every init-seconds (default 40) and backs off by 10 s per poll in which no job
# finished, up to 180 s: on one node with short jobs that wait dominates. Poll every 5 s instead.
prof["slurm-init-seconds-before-status-checks"] = 5
open(dst, "w").write("# derived from workflow/profiles/slurm by workflow/scripts/slurm_local.sh profile\n"
                     + yaml.safe_dump(prof, sort_keys=False))
PY
  echo "$DIR/profile"
}

status() {
  [ -f "$CONF" ] || { echo "slurm_local: not configured ($CONF missing)"; exit 1; }
  SLURM_CONF="$CONF" sinfo
  SLURM_CONF="$CONF" squeue
}

case "${1:-}" in
  install) install ;;
  start) start ;;
  stop) stop ;;
  status) status ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  profile) profile ;;
  *) echo "usage: $0 install|start|stop|status|env|profile" >&2; exit 2 ;;
esac
