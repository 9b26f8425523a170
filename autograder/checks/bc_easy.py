"""P1 end to end: BC trained with the student's BCPolicy and bc_loss flies the easy course."""

import pytest

from autograder.thresholds import BC_EASY_MIN_MEAN, EVAL_SEED, TRAIN_SEED


@pytest.mark.points(2)
def check_bc_flies_the_easy_course(worker):
    from autograder.harness import trained_policy
    from flappy import evaluate, recipes

    # Trained in the sandboxed worker; the episodes run here, one chunk asked of it per query.
    policy, run, _ = trained_policy(worker, "bc", "easy", TRAIN_SEED, recipes.BC_TRAIN)
    result = evaluate(policy, "easy", n_episodes=50, seed=EVAL_SEED, progress=False)
    assert result.mean >= BC_EASY_MIN_MEAN, (
        f"BC trained with your BCPolicy and bc_loss flew {result.summary()} on the easy course; it should reach "
        f"{BC_EASY_MIN_MEAN:g} (the final training loss was {sum(run.losses[-50:]) / 50:.4f})")
