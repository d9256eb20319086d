#!/bin/bash
# One rpp worker per node (one slot per GPU Slurm gives it), all against one PostgreSQL database.
#
#   export JOBS_DB=postgresql://user@dbhost:5432/rpp
#   python -m jobs.submit grids/paper/inertia.yaml             # once, from anywhere
#   sbatch --nodes=4 jobs/slurm/worker.sbatch                  # as many nodes as you like
#   sbatch --gpus-per-node=0 --cpus-per-task=32 jobs/slurm/worker.sbatch   # a CPU partition
#
# Jobs are claimed with FOR UPDATE SKIP LOCKED, so any number of nodes can share the queue. Put
# RUNS_DIR on a filesystem every node sees, so that a job whose node died resumes from its
# checkpoint on another node once its lease expires.
#
# Near the time limit Slurm sends SIGTERM (--signal): the running jobs checkpoint and go back to
# the queue, and this allocation requeues itself (RPP_REQUEUE=0: it does not), so a later one picks
# them up where they stopped. Tested on a one-node slurm-wlm 22.05 (tests/test_jobs_slurm.py).
#SBATCH --job-name=rpp-worker
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@120          # SIGTERM two minutes before the time limit
#SBATCH --requeue
#SBATCH --open-mode=append           # a requeued allocation appends to the same log
#SBATCH --output=rpp-worker-%j.out

set -euo pipefail
: "${JOBS_DB:?set JOBS_DB to the shared PostgreSQL URL}"
RUNS_DIR=${RUNS_DIR:-$HOME/rpp-runs}
cd "${SLURM_SUBMIT_DIR:-$PWD}"
VENV=${RPP_VENV:-.venv}
if [ -f "$VENV/bin/activate" ]; then source "$VENV/bin/activate"; fi
echo "rpp-worker: allocation $SLURM_JOB_ID (restart ${SLURM_RESTART_COUNT:-0}) on $(hostname) at $(date -Is)"

# srun starts one task per node; each task starts one slot per GPU Slurm gave it
# (CUDA_VISIBLE_DEVICES is set by Slurm, and --devices auto reads it; no GPU: CPU slots).
srun --kill-on-bad-exit=0 python -m jobs.worker --devices auto --until-empty --runs-dir "$RUNS_DIR" --progress off &
pid=$!
warned=0
# Slurm's warning goes to this shell only (B:): pass it to the workers of every step as a plain
# SIGTERM (scancel --signal leaves the steps running; srun itself would cancel them on a TERM)
trap 'warned=1; scancel --signal=TERM "$SLURM_JOB_ID" 2>/dev/null || kill -TERM "$pid" 2>/dev/null || true' TERM
set +e
wait "$pid"; rc=$?
while [ "$warned" = 1 ] && kill -0 "$pid" 2>/dev/null; do wait "$pid"; rc=$?; done  # wait returns at the trap
set -e
if [ "$warned" = 1 ]; then
  if [ "${RPP_REQUEUE:-1}" = 1 ]; then
    echo "rpp-worker: time limit near; the workers checkpointed and re-queued their jobs; requeueing this allocation"
    scontrol requeue "$SLURM_JOB_ID"
  fi
  exit 0
fi
exit "$rc"
