"""P2 end to end: flow matching trained with the student's interpolate and loss, sampled with their sample."""

import pytest

from autograder.course.thresholds import EVAL_SEED, FM_HARD_MIN_MEAN, FM_HARD_TRAIN, TRAIN_SEED


@pytest.mark.points(4)
def check_flow_matching_flies_the_hard_course(worker, pytestconfig, record_property):
    from autograder.grading.measurements import describe_episodes, flight_figure
    from autograder.grading.training_cache import episodes_once, flights_once, trained_flow_policy
    from flappy import evaluate

    def fly():
        policy, run, training = trained_flow_policy(worker, FM_HARD_TRAIN, TRAIN_SEED)
        result = flights_once(policy, training, f"hard, 50 episodes, seed {EVAL_SEED}",
                              lambda actor: evaluate(actor, "hard", n_episodes=50, seed=EVAL_SEED, progress=False,
                                                     record_paths=True))
        return result, run

    result, losses = episodes_once(pytestconfig.getoption("--notebook"), "fm_hard", FM_HARD_TRAIN, TRAIN_SEED, fly)
    what = "flow matching trained with your interpolate and flow_matching_loss, sampled with your sample,"
    record_property("measured", describe_episodes(result, what))
    record_property("figure", flight_figure(result, FM_HARD_MIN_MEAN, "flow matching with your interpolate, "
                                                                      "flow_matching_loss and sample"))
    assert result.mean >= FM_HARD_MIN_MEAN, (
        f"flow matching trained with your interpolate and flow_matching_loss, sampled with your sample, flew "
        f"{result.summary()} on the hard course; it should reach {FM_HARD_MIN_MEAN:g} "
        f"(final training loss {sum(losses[-50:]) / 50:.4f})")
