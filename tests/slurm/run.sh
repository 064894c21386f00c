#!/usr/bin/env bash
# The Slurm path on a real single-node Slurm (started by .ci/slurm-cluster up):
#  1. `softgrain slurm --submit` of a small sweep as 3 shards into a directory whose name would
#     run commands if a script re-parsed it; the final job completes, runs once, injects nothing,
#     writes the report, and its aggregate equals a local `run` of the same sweep byte for byte;
#     every shard log names its shard;
#  2. a broken submission (the array script submitted as 2 tasks, skipping a shard) makes every
#     task refuse and the final job fail with the status exit code, making no results; the
#     scripts' own submit.sh then finishes the dataset;
#  3. a sweep with replicas that fail (law area bursts): the final job makes the results of the
#     done ones, says that submitting again changes nothing, and exits 10.
# Usage: tests/slurm/run.sh SOFTGRAIN_BINARY
set -euo pipefail
bin=$(realpath "${1:?usage: tests/slurm/run.sh SOFTGRAIN_BINARY}")
sweep=$(realpath "$(dirname "$0")/small.toml")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"

wait_idle() { # every job of ours finished, bounded
  for _ in $(seq 300); do
    [[ -z "$(squeue -h)" ]] && return 0
    sleep 1
  done
  echo "slurm test: jobs still queued after 300 s" >&2
  squeue >&2
  return 1
}
job_state() { scontrol show job "$1" | sed -nE 's/.*JobState=([A-Z_]+).*/\1/p'; }
fail() { echo "slurm test: $*" >&2; exit 1; }

# 1. a complete run
odd="$work/run \$(touch SUBST) 'x'; touch INJECTED; '"
"$bin" slurm "$sweep" --out "$odd" --shards 3 --submit | tee submit.log
wait_idle
final=$(sed -nE 's/.*final job ([0-9]+).*/\1/p' submit.log)
[[ -n "$final" ]] || fail "no final job id in: $(cat submit.log)"
[[ "$(job_state "$final")" == COMPLETED ]] || fail "final job $final is $(job_state "$final")"
[[ ! -e INJECTED && ! -e SUBST && ! -e "$work/INJECTED" ]] || fail "a path was run as a command"
n_final=$(ls "$odd/slurm/logs" | grep -c '^final-')
[[ "$n_final" == 1 ]] || fail "the final job ran $n_final times"
n_shards=$(ls "$odd/slurm/logs" | grep -c '^shard-')
[[ "$n_shards" == 3 ]] || fail "$n_shards shard logs, not 3"
"$bin" status "$odd" --json > status.json
python3 - status.json <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
assert s["complete"] and s["done"] == s["planned"] == 6 and s["exit_code"] == 0, s
PY
grep -q "Tail-fit verdicts" "$odd/report.html" || fail "the final job wrote no report of the aggregated dataset"
for i in 0 1 2; do
  grep -q "shard $i of 3" "$odd"/slurm/logs/shard-* || fail "no shard log names shard $i"
done
"$bin" run "$sweep" --out "$work/local" --quiet
[[ -s "$work/local/report.html" ]] || fail "a local run wrote no report"
for f in "$work/local/agg/"*.parquet; do
  cmp "$f" "$odd/agg/$(basename "$f")" || fail "$(basename "$f") differs from the local run's"
done
echo "slurm test: 3 shards and one final job, aggregate identical to a local run"

# 2. a broken submission: 2 array tasks for scripts written for 3 shards
"$bin" slurm "$sweep" --out "$work/broken" --shards 3 > /dev/null
array=$(sbatch --parsable --array=0-1 --output="$work/broken/slurm/logs/shard-%A_%a.log" "$work/broken/slurm/array.sh")
final=$(sbatch --parsable --dependency="afterany:$array" --output="$work/broken/slurm/logs/final-%j.log" "$work/broken/slurm/finish.sh")
wait_idle
[[ "$(job_state "$final")" == FAILED ]] || fail "the final job of a broken array is $(job_state "$final")"
grep -q "so that no shard is skipped" "$work/broken/slurm/logs/shard-${array}_0.log" || fail "no refusal in the shard log"
grep -q "pending or damaged" "$work/broken/slurm/logs/final-$final.log" || fail "the final job did not say why"
grep -q -- "--allow-partial" "$work/broken/slurm/logs/final-$final.log" || fail "the final job did not name --allow-partial"
[[ ! -e "$work/broken/agg" ]] || fail "a broken dataset was aggregated"
code=0
"$bin" status "$work/broken" --quick > /dev/null || code=$?
[[ "$code" == 11 ]] || fail "status of a dataset with pending replicas exits $code, not 11"
# resubmitting the scripts' own submission finishes it
bash "$work/broken/slurm/submit.sh" | tee resubmit.log
wait_idle
final=$(sed -nE 's/.*final job ([0-9]+).*/\1/p' resubmit.log)
[[ "$(job_state "$final")" == COMPLETED ]] || fail "the resubmitted final job is $(job_state "$final")"
"$bin" status "$work/broken" > /dev/null || fail "the resubmission left the dataset incomplete"
for f in "$work/local/agg/"*.parquet; do
  cmp "$f" "$work/broken/agg/$(basename "$f")" || fail "resubmitted: $(basename "$f") differs"
done
echo "slurm test: a skipped shard fails the final job; resubmitting finishes the dataset"

# 3. failed replicas: results of the done ones, exit 10, no loop
"$bin" slurm "$(dirname "$sweep")/burst.toml" --out "$work/burst" --shards 2 --submit | tee burst.log
wait_idle
final=$(sed -nE 's/.*final job ([0-9]+).*/\1/p' burst.log)
[[ "$(job_state "$final")" == FAILED ]] || fail "the final job with failed replicas is $(job_state "$final")"
scontrol show job "$final" | grep -q "ExitCode=10:0" || fail "the final job with failed replicas did not exit 10"
grep -q "submitting again does not change" "$work/burst/slurm/logs/final-$final.log" || fail "the final job did not say what failures mean"
[[ -s "$work/burst/report.html" && -s "$work/burst/agg/tail_fits.parquet" ]] || fail "no results of the done replicas"
echo "slurm test: failed replicas get results of the done ones and exit 10"
