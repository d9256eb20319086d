#!/bin/bash
# One rpp worker per GPU on each node, all against one PostgreSQL database.
#
#   export JOBS_DB=postgresql://user@dbhost:5432/rpp
#   python -m jobs.submit grids/paper/inertia.yaml             # once, from anywhere
#   sbatch --nodes=4 jobs/slurm/worker.sbatch                  # as many nodes as you like
#
# Jobs are claimed with FOR UPDATE SKIP LOCKED, so any number of nodes can share the
# queue. Put RUNS_DIR on a filesystem every node sees, so that a job whose node died
# resumes from its checkpoint on another node once its lease expires.
#SBATCH --job-name=rpp-worker
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@120          # SIGTERM two minutes before the time limit: jobs checkpoint and re-queue
#SBATCH --output=rpp-worker-%j-%N.out

set -euo pipefail
: "${JOBS_DB:?set JOBS_DB to the shared PostgreSQL URL}"
RUNS_DIR=${RUNS_DIR:-$HOME/rpp-runs}
cd "${SLURM_SUBMIT_DIR:-$PWD}"
source .venv/bin/activate

# srun starts one task per node; each task starts one slot per GPU Slurm gave it
# (CUDA_VISIBLE_DEVICES is set by Slurm, and --devices auto reads it).
srun --kill-on-bad-exit=0 python -m jobs.worker --devices auto --until-empty --runs-dir "$RUNS_DIR" --progress off &
pid=$!
trap 'kill -TERM $pid; wait $pid' TERM   # pass Slurm's warning signal on to the workers
wait $pid
