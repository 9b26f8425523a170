"""Budgets and pass marks of the end-to-end tasks, with the measurements they rest on.

Each pass mark sits well below what the reference reaches and well above what a
broken submission reaches; the figures behind them are in benchmarks/RESULTS.md
("Grading thresholds"), measured with ``python -m benchmarks.bench_thresholds``.
"""

from dataclasses import replace

from flappy.recipes import FM_TRAIN

TRAIN_SEED = 0
EVAL_SEED = 1  # courses the notebook's own evaluation (seed 0) never showed

BC_EASY_MIN_MEAN = 900.0

# Grading trains for fewer steps than the notebook, to keep one submission's grading short.
FM_HARD_TRAIN = replace(FM_TRAIN, steps=1200)
FM_HARD_MIN_MEAN = 800.0
