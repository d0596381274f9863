#!/usr/bin/env bash
# Regenerate the task models shipped with taskpose: for each task, N valid
# samples from its simulated cell (Algorithm 1, resumable), then the fit.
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
done
