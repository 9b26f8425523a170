"""P1 end to end: BC trained with the student's BCPolicy and bc_loss flies the easy course."""

import pytest

from autograder.course.thresholds import BC_EASY_MIN_MEAN, EVAL_SEED, TRAIN_SEED


@pytest.mark.points(2)
def check_bc_flies_the_easy_course(worker, pytestconfig, record_property):
    from autograder.grading.worker_client import trained_policy
    from autograder.grading.measurements import describe_episodes, flight_figure
    from autograder.grading.training_cache import episodes_once
    from flappy import evaluate, recipes

    def fly():
        # Trained in the sandboxed worker; the episodes run here, one chunk asked of it per query.
        policy, run, _ = trained_policy(worker, "bc", "easy", TRAIN_SEED, recipes.BC_TRAIN)
        return evaluate(policy, "easy", n_episodes=50, seed=EVAL_SEED, progress=False, record_paths=True), run

    result, losses = episodes_once(pytestconfig.getoption("--notebook"), "bc_easy", recipes.BC_TRAIN, TRAIN_SEED, fly)
    record_property("measured", describe_episodes(result, "BC trained with your BCPolicy and bc_loss"))
    record_property("figure", flight_figure(result, BC_EASY_MIN_MEAN, "BC trained with your BCPolicy and bc_loss"))
    assert result.mean >= BC_EASY_MIN_MEAN, (
        f"BC trained with your BCPolicy and bc_loss flew {result.summary()} on the easy course; it should reach "
        f"{BC_EASY_MIN_MEAN:g} (the final training loss was {sum(losses[-50:]) / 50:.4f})")
