#!/usr/bin/env bash
# Run a sweep as a Slurm job array of N shards, then aggregate with a dependent job.
#
#   sbatch --array=0-7 sweeps/slurm-array.sh sweeps/demo.toml results/demo
#
# Each array task runs shard $SLURM_ARRAY_TASK_ID of $SLURM_ARRAY_TASK_COUNT (softgrain reads
# both variables when --shard is not given), one replica per core, writing into the same dataset
# directory; files are written atomically, so shards never see each other's partial files. A
# shard that dies can simply be resubmitted: finished replicas are skipped. Task 0 submits the
# aggregation job, which starts once every task of the array has finished
# (--dependency=afterany, so a failed shard does not block it; `softgrain status` reports gaps).
#
#SBATCH --job-name=softgrain
#SBATCH --cpus-per-task=8
#SBATCH --time=12:00:00
#SBATCH --output=softgrain-%A_%a.log
set -euo pipefail
sweep=${1:?usage: sbatch --array=0-N sweeps/slurm-array.sh SWEEP.toml OUT_DIR}
out=${2:?usage: sbatch --array=0-N sweeps/slurm-array.sh SWEEP.toml OUT_DIR}
bin=${SOFTGRAIN:-softgrain}

if [[ "${SLURM_ARRAY_TASK_ID:-0}" == "0" && -n "${SLURM_ARRAY_JOB_ID:-}" ]]; then
  sbatch --dependency="afterany:${SLURM_ARRAY_JOB_ID}" --job-name=softgrain-agg \
    --cpus-per-task=2 --time=2:00:00 --output="softgrain-agg-%j.log" \
    --wrap="$bin status '$out' && $bin compact '$out' --merge && $bin aggregate '$out'"
fi

# Progress goes to the log as periodic lines (stderr is not a terminal under Slurm).
"$bin" run "$sweep" --out "$out" --threads "${SLURM_CPUS_PER_TASK:-1}" --log-every 60
