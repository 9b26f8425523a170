"""Budgets and pass marks of the end-to-end tasks, and the measurements they rest on.

Each pass mark sits well below what the reference reaches and well above what the
failing alternatives reach. Measured on 2 CPU cores with ``make bench-marks`` (50
episodes, evaluation seed 1, ``GRADER_THREADS`` torch threads; the table is in
benchmarks/RESULTS.md, "Pass marks"):

* ``test_fm_hard`` — the reference trained as the notebook trains it (``FM_TRAIN``, 600 steps):
  960, 948 and 992 for training seeds 0, 1, 2 (grading uses seed 0). The same
  networks sampled with one Euler step, which collapses to the mean: 227, 683, 262;
  BC on hard: 199 to 299. Pass mark 750.
* ``test_bc_easy`` — BC with the reference blanks: 1000 for every seed; pass mark 900.
* ``test_dagger_hard`` — the grader's DAgger loop with the reference ``dagger_iteration``:
  1000 for training seeds 0, 1, 2; with the learner's own chunks as labels 199, 728, 309;
  with a random-gap labeller 199, 199, 255; the start alone (250 pairs) 255, 354, 249.
  Pass mark 900 (section "Pass marks, Problem 3").
* ``test_dagger_tilt`` — the same loop in the tilt setting (``TILT_DAGGER``): 1000 for training
  seeds 0, 1, 2; labels on the expert's own path 73, 73, 75; no expert asked (plain BC) 60, 57,
  57; the learner's own chunks as labels 104, 115, 68; the hard course's labelling call without
  the states raises (0); the start alone 60, 61, 59. A beta that never decays flies 1000.
  Pass mark 900, as on the hard course: everything that must fail tips over below 120
  (section "Pass marks, Problem 3 (tilt)").

Grading trains for the notebook's steps, no fewer: the recipe was chosen as the shortest that
flies a median of 950 or more over 3 seeds (benchmarks/RESULTS.md, "Flow matching's training
budget"); with less, a correct submission whose random draws come in another order lands too
close to the pass mark.
"""

TRAIN_SEED = 0
EVAL_SEED = 1  # courses the notebook's own evaluation (seed 0) never showed

BC_EASY_MIN_MEAN = 900.0

DAGGER_HARD_MIN_MEAN = 900.0
DAGGER_TILT_MIN_MEAN = 900.0

FM_HARD_MIN_MEAN = 750.0

# Grader processes compute with this many torch threads, whatever the machine. Float
# sums come out in a different order with another thread count, so a training would
# end in slightly different weights, and a submission near a pass mark could pass on
# one machine and fail on another. One thread also lets a course grade several
# submissions side by side without the processes fighting over cores.
GRADER_THREADS = 1


def __getattr__(name):
    # FM_HARD_TRAIN, the notebook's budget (see above), is a TrainConfig of flappy.recipes, which imports
    # torch: read on first use, so that the processes that only need a seed or a pass mark (every nbgrader
    # command, through the course's config, and python -m autograder's parent) start without torch.
    if name == "FM_HARD_TRAIN":
        from flappy.recipes import FM_TRAIN

        return FM_TRAIN
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
