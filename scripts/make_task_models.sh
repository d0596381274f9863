#!/usr/bin/env bash
# Regenerate the task models shipped with taskpose: for each task, N valid
# samples from its simulated cell (Algorithm 1, resumable), the fit, and the
# controlled per-axis validation (paper Fig. 1, 30 trials per point).
# Usage: scripts/make_task_models.sh [N=3300] [tasks...]   (run from the repository root)
set -euo pipefail
N=${1:-3300}
shift || true
TASKS=${*:-task1 task2 task3 task4}
OUT=src/taskpose/data/models
BIN=${BIN:-.venv/bin}
mkdir -p "$OUT"
for task in $TASKS; do
  seed=${task//[!0-9]/}
  "$BIN/taskpose" sample --task "$task" -n "$N" -o "$OUT/${task}_samples.csv" --seed "$seed" --resume
  "$BIN/taskpose" fit "$OUT/${task}_samples.csv" --task "$task" -o "$OUT/${task}.npz"
  "$BIN/taskpose" validate --task "$task" --model "$OUT/${task}.npz" --trials 30 -o "build/validation/$task"
  cp "build/validation/$task/validation.csv" "$OUT/${task}_validation.csv"
  cp "build/validation/$task/validation.png" "$OUT/${task}_validation.png"
done
