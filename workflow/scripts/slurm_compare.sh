#!/usr/bin/env bash
# One target run twice, locally (`--cores N`) and through this host's single-node SLURM cluster
# (slurm_local.sh, the derived profile), in two fresh work dirs; then every finished stage's file
# manifest and the named files are compared byte for byte.
#   bash workflow/scripts/slurm_compare.sh TARGET [CONFIGFILE ...] [-- FILE ...]
#   bash workflow/scripts/slurm_compare.sh sweep config/tiny.yaml /tmp/two_seeds.yaml -- results/sweep/summary.csv
# CONFIGFILEs are relative to the repository (or absolute). FILEs (default: none beyond the
# manifests) are paths inside the work dir that must be identical. Work dirs live in
# $SPLATRL_COMPARE_DIR (default /tmp/splatrl-compare): local/ and slurm/, each with its log and
# wall time. The cluster is started when it is not running and stopped again only if this script
# started it. Exit status 0 only when both runs succeed and nothing differs. Runs as root.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
OUT="${SPLATRL_COMPARE_DIR:-/tmp/splatrl-compare}"
CORES="${SPLATRL_COMPARE_CORES:-$(nproc)}"
[ $# -ge 1 ] || { sed -n 2,11p "$0" >&2; exit 2; }
TARGET="$1"; shift
CONFIGS=(); FILES=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
  f="$1"; [ "${f#/}" = "$f" ] && f="$ROOT/$f"
  [ -f "$f" ] || { echo "slurm_compare: config file $1 does not exist" >&2; exit 2; }
  CONFIGS+=("$f"); shift
done
[ "${1:-}" = "--" ] && { shift; FILES=("$@"); }
PY="${PYTHON:-$(command -v python)}"
SM=("$PY" -m snakemake -s "$ROOT/Snakefile")
SL="$ROOT/workflow/scripts/slurm_local.sh"

started=0
if ! bash "$SL" status >/dev/null 2>&1; then bash "$SL" start >/dev/null; started=1; fi
cleanup() { [ "$started" = 1 ] && bash "$SL" stop >/dev/null || true; }
trap cleanup EXIT
eval "$(bash "$SL" env)"
export SLURM_CONF
PROFILE="$(PYTHON="$PY" bash "$SL" profile | tail -1)"
JOBCOMP="$(dirname "$SLURM_CONF")/log/jobcomp.log"
jobs_before=$(grep -c 'JobState=' "$JOBCOMP" 2>/dev/null || true)

rm -rf "$OUT/local" "$OUT/slurm"
for side in local slurm; do mkdir -p "$OUT/$side"; cp -r "$ROOT/config" "$OUT/$side/config"; done
cf=(); [ ${#CONFIGS[@]} -gt 0 ] && cf=(--configfile "${CONFIGS[@]}")

run() {  # side, extra snakemake arguments...
  local side="$1"; shift; local t0 rc=0
  t0=$(date +%s)
  (cd "$OUT/$side" && "${SM[@]}" -d "$OUT/$side" "$@" "$TARGET" "${cf[@]}") > "$OUT/$side/run.log" 2>&1 || rc=$?
  echo "$side: rc $rc, wall $(( $(date +%s) - t0 )) s (log $OUT/$side/run.log)"
  return $rc
}
ok=1
run local --cores "$CORES" || ok=0
run slurm --profile "$PROFILE" || ok=0
jobs_after=$(grep -c 'JobState=' "$JOBCOMP" 2>/dev/null || true)
echo "slurm: $(( jobs_after - jobs_before )) SLURM jobs in $JOBCOMP ($(tail -n +$(( jobs_before + 1 )) "$JOBCOMP" | grep -c 'JobState=COMPLETED' || true) COMPLETED)"
[ "$ok" = 1 ] || { echo "slurm_compare: a run failed" >&2; exit 1; }

"$PY" - "$OUT" "${FILES[@]}" <<'EOF'
import hashlib, json, sys
from pathlib import Path

out, files = Path(sys.argv[1]), sys.argv[2:]

from splatrl.record import compared  # leaves out TensorBoard's event files (wall-clock time, host, PID)

def manifests(res: Path) -> dict:
    return {f"{r.parent.parent.name}/{r.parent.name}": compared(json.loads(r.read_text())["manifest"])
            for r in res.glob("*/*/stage.json")}

a, b = manifests(out / "local" / "results"), manifests(out / "slurm" / "results")
bad = sorted(set(a) ^ set(b)) + sorted(k for k in set(a) & set(b) if a[k] != b[k])
print(f"compare: {len(a)} stage folders locally, {len(b)} through SLURM, {len(bad)} differ" + (f": {bad}" if bad else ""))
for f in files:
    x, y = (out / side / f for side in ("local", "slurm"))
    if not (x.is_file() and y.is_file()):
        print(f"compare: {f} missing ({'local' if not x.is_file() else 'slurm'})"); bad.append(f); continue
    same = x.read_bytes() == y.read_bytes()
    print(f"compare: {f} {'identical' if same else 'DIFFERS'} (sha256 {hashlib.sha256(x.read_bytes()).hexdigest()[:16]})")
    bad += [] if same else [f]
sys.exit(1 if bad else 0)
EOF
