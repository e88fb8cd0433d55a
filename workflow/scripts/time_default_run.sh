#!/usr/bin/env bash
# The default run of one commit from a fresh clone, as a new user runs it, timed: clone, the
# README's setup command, an empty results/, `/usr/bin/time -v snakemake --cores 2 all`, then
# `benchmarks/pipeline.py --jobs`. Runs of several commits one after the other on one quiet
# machine compare (docs/results/speed/).
#
#   bash workflow/scripts/time_default_run.sh COMMIT DIR OUT [ENV=VALUE ...]
#
# COMMIT: what to clone (from this repository); DIR: the clone (replaced); OUT: a folder that gets
# setup.txt, time.txt, snakemake.log, stage_times.txt and table1.md; ENV=VALUE: variables for the
# run (e.g. SPLATRL_NUMERICS=native). $SNAKEMAKE_ARGS (word-split) is added to the snakemake command
# (e.g. "--configfile /tmp/shortfall_record.yaml" for a commit whose default stops at a shortfall).
# Exit status: snakemake's.
set -uo pipefail
commit=$1 dir=$2 out=$3
shift 3
src=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$dir"
mkdir -p "$out"
git clone -q "$src" "$dir" && git -C "$dir" checkout -q "$commit" || exit 1
cd "$dir"
{ /usr/bin/time -v bash workflow/scripts/setup_env.sh; } > "$out/setup.txt" 2>&1 || { echo "setup failed: $out/setup.txt" >&2; exit 1; }
. .venv/bin/activate
echo "commit $(git rev-parse HEAD) started $(date -u +%FT%TZ) env: $*" > "$out/time.txt"
# shellcheck disable=SC2086
env "$@" /usr/bin/time -v snakemake --cores 2 all ${SNAKEMAKE_ARGS:-} > "$out/snakemake.log" 2>> "$out/time.txt"
rc=$?
echo "ended $(date -u +%FT%TZ) rc $rc" >> "$out/time.txt"
# shellcheck disable=SC2086
env "$@" python benchmarks/pipeline.py --jobs $(echo "${SNAKEMAKE_ARGS:-}" | grep -o -- '--configfile [^ ]*') > "$out/stage_times.txt" 2>&1
cp results/table1/*/table1.md "$out/table1.md" 2>/dev/null
exit $rc
