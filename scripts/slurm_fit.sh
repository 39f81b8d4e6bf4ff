#!/bin/bash
# Slurm batch script for a cohort fit across nodes (fitting/README.md, "MPI and Slurm").
#   sbatch scripts/slurm_fit.sh fit.toml fits.h5
# fit.toml holds the fit's settings (`cvsid fit --config`; the resolved configuration recorded in
# any /fit file is one). Rank 0 hands out one patient at a time to whichever rank has a free
# thread (patients differ up to 100x in cost) and commits every finished patient to OUT.part, so
# only rank 0 writes: OUT's directory need only be visible to the node of rank 0. A job that hits
# its time limit or loses a node is continued by submitting the same script again: --resume
# refits only the patients not committed yet (any rank count), and refuses a changed fit.toml,
# manifest or data file; an OUT.part with nothing committed yet (a job stopped while creating
# it, or a population fit before its first checkpoint) is replaced by a fresh run.
#SBATCH --job-name=cvsid-fit
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --time=12:00:00
#SBATCH --output=cvsid-fit-%j.log
set -euo pipefail

CONFIG=${1:?usage: sbatch slurm_fit.sh CONFIG.toml OUT.h5}
OUT=${2:?usage: sbatch slurm_fit.sh CONFIG.toml OUT.h5}
CVSID=${CVSID:-cvsid}              # path of the cvsid executable (built with CVSID_WITH_MPI=ON)
THREADS=${SLURM_CPUS_PER_TASK:-1}  # patients fitted at once per rank (one per core)
mkdir -p "$(dirname "$OUT")"

# srun starts the ranks through PMIx (OpenMPI built with Slurm support); with a plain OpenMPI
# installation use instead:  mpirun -np "$SLURM_NTASKS" --map-by ppr:1:node:pe="$THREADS" ...
# At the time limit Slurm sends SIGTERM: cvsid fit keeps the committed patients and exits 143.
srun --mpi=pmix --cpu-bind=cores \
  "$CVSID" --threads "$THREADS" fit --config "$CONFIG" --out "$OUT" --resume
