#!/bin/bash
# A parameter sweep on a Slurm cluster: one shard per array task, each a `host-sim sweep` of its
# share of the grid (points with index mod N = K - 1), run on the CPUs the task was given. Submit
# from the directory that is to hold shards/ (host-sim on the PATH of the compute nodes):
#
#   sbatch examples/slurm/sweep-array.sh [more host-sim sweep options, e.g. --duration 5]
#
# then, once every task has ended (or as a job of its own: --dependency=afterok:JOBID):
#
#   host-sim sweep-merge shards/* --out merged
#
# merged/sweep.csv is then byte for byte the one-process `host-sim sweep` of the same grid
# (.ci/slurm checks it on a one-node cluster). SWEEP_EI and SWEEP_MASS replace the grid
# (FROM:TO:POINTS), and `sbatch --array=1-N` the number of shards.
#SBATCH --job-name=fip-sweep
#SBATCH --array=1-8
set -euo pipefail
EI=${SWEEP_EI:-1.0:3.0:41}      # beam stiffness EI (N m^2)
MASS=${SWEEP_MASS:-0.05:0.2:31} # tip mass (kg)
host-sim sweep --grid beam.ei_nm2=$EI --grid tip.mass_kg=$MASS "$@" \
  --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT --jobs ${SLURM_CPUS_PER_TASK:-1} \
  --out shards/$SLURM_ARRAY_TASK_ID
