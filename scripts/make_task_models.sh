#!/usr/bin/env bash
# Regenerate the task models shipped with taskpose: for each task, N valid
# samples from its simulated cell (Algorithm 1, resumable), both fits (the
# paper's Nadaraya-Watson, <task>.npz, and the boundary model,
# <task>_boundary.npz), and the validation of the paper's model: the
# controlled per-axis experiments (paper Fig. 1, 30 trials per point) and the
# held-out off-axis points (200 centred points, 10 trials each, resumable).
# The boundary model is then held against the same off-axis attempts (replayed
# from their log: no attempt is run twice).
# The cells are the UR5 cells with the version-2 parts (setup sim-ur5); SETUP=sim gives the
# slides cells the data shipped before them came from.
# Usage: scripts/make_task_models.sh [N=3300] [tasks...]   (run from the repository root)
set -euo pipefail
N=${1:-3300}
shift || true
TASKS=${*:-task1 task2 task3 task4}
# OUT: where the models go (a build folder first, so that no commit ships a mix of cells);
# VAL: the validations' working folders (their attempt logs resume).
OUT=${OUT:-src/taskpose/data/models}
VAL=${VAL:-build/validation}
BIN=${BIN:-.venv/bin}
SETUP=${SETUP:-sim-ur5}
# The off-axis points' seed: one that no choice of model form saw (the forms were chosen on
# cross-validation of the samples alone, scripts/study_models.py).
OFFAXIS_SEED=${OFFAXIS_SEED:-17}
mkdir -p "$OUT"
for task in $TASKS; do
  seed=${task//[!0-9]/}
  "$BIN/taskpose" sample --task "$task" -n "$N" -o "$OUT/${task}_samples.csv" --seed "$seed" --resume --setup "$SETUP"
  "$BIN/taskpose" fit "$OUT/${task}_samples.csv" --task "$task" -o "$OUT/${task}.npz"
  "$BIN/taskpose" fit "$OUT/${task}_samples.csv" --task "$task" --estimator boundary -o "$OUT/${task}_boundary.npz"
  "$BIN/taskpose" validate --task "$task" --model "$OUT/${task}.npz" --measures controlled --trials 30 --setup "$SETUP" \
    -o "$VAL/$task"
  cp "$VAL/$task/validation.csv" "$OUT/${task}_validation.csv"
  cp "$VAL/$task/validation.png" "$OUT/${task}_validation.png"
  "$BIN/taskpose" validate --task "$task" --model "$OUT/${task}.npz" --measures offaxis --seed "$OFFAXIS_SEED" --setup "$SETUP" \
    -o "$VAL/$task"
  cp "$VAL/$task/offaxis.csv" "$OUT/${task}_offaxis.csv"
  cp "$VAL/$task/offaxis.png" "$OUT/${task}_offaxis.png"
  "$BIN/taskpose" validate --task "$task" --model "$OUT/${task}_boundary.npz" --measures offaxis \
    --seed "$OFFAXIS_SEED" --setup "$SETUP" -o "$VAL/$task"
  cp "$VAL/$task/offaxis.png" "$OUT/${task}_boundary_offaxis.png"
done
