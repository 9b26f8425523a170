import numpy as np
import pytest
import torch

from flappy import Expert, evaluate, record_rollout
from flappy.layout import episode_seeds
from flappy.rollout import EVAL_SALT


class TorchMidpoint(torch.nn.Module):
    def forward(self, states):
        assert isinstance(states, torch.Tensor) and states.dtype == torch.float32
        return ((states[:, 1:2] + states[:, 2:3]) / 2).expand(-1, 20)


def test_torch_module_and_numpy_callable_see_the_same_episodes(midpoint_policy):
    a = evaluate(midpoint_policy, "hard", n_episodes=8, seed=3, progress=False)
    b = evaluate(TorchMidpoint(), "hard", n_episodes=8, seed=3, progress=False)
    np.testing.assert_array_equal(a.lengths, b.lengths)


def test_same_seed_same_courses_other_seed_other_courses():
    assert episode_seeds(0, 5, EVAL_SALT) == episode_seeds(0, 5, EVAL_SALT)
    assert episode_seeds(0, 5, EVAL_SALT) != episode_seeds(1, 5, EVAL_SALT)
    assert episode_seeds(0, 3, EVAL_SALT) == episode_seeds(0, 5, EVAL_SALT)[:3]


def test_policy_is_called_once_per_query_for_all_live_episodes(upper_gap_policy):
    batches = []

    def policy(states):
        batches.append(states.shape)
        return upper_gap_policy(states)

    evaluate(policy, "hard", n_episodes=6, seed=0, progress=False)
    assert batches[0] == (6, 4) and len(batches) == 100


def test_stochastic_torch_policy_is_reproducible():
    class Noisy(torch.nn.Module):
        def forward(self, states):
            return (0.5 + 0.05 * torch.randn(len(states), 1)).expand(-1, 20).clamp(0, 1)

    a = evaluate(Noisy(), "easy", n_episodes=5, seed=0, progress=False)
    b = evaluate(Noisy(), "easy", n_episodes=5, seed=0, progress=False)
    np.testing.assert_array_equal(a.lengths, b.lengths)


@pytest.mark.parametrize(
    "bad, message",
    [
        (lambda s: np.zeros((len(s), 10), np.float32), r"shape \(4, 10\).*\(4, 20\)"),
        (lambda s: np.zeros((len(s), 20), np.int64), "dtype int64"),
        (lambda s: np.full((len(s), 20), np.nan, np.float32), "NaN"),
        (lambda s: np.full((len(s), 20), 1.3, np.float32), r"outside \[0, 1\].*clamp"),
        (lambda s: torch.zeros(len(s), 20, 1), r"shape \(4, 20, 1\)"),
    ],
)
def test_bad_policy_output_gets_a_clear_error(bad, message):
    with pytest.raises(ValueError, match=message):
        evaluate(bad, "hard", n_episodes=4, progress=False)


def test_not_a_policy():
    with pytest.raises(TypeError, match="callable"):
        evaluate("expert", "hard", n_episodes=2, progress=False)
    with pytest.raises(ValueError, match="unknown mode"):
        evaluate(Expert(), "medium", n_episodes=2, progress=False)


def test_expert_runs_through_evaluate_with_crash_counts():
    result = evaluate(Expert(0), "hard", n_episodes=5, seed=0, progress=False)
    assert result.crash_counts == {None: 5}
    assert "1000.0 ± 0.0" in result.summary()


def test_record_rollout_matches_evaluate_and_keeps_frames(midpoint_policy):
    rollout = record_rollout(midpoint_policy, "hard", seed=0, episode=2)
    result = evaluate(midpoint_policy, "hard", n_episodes=3, seed=0, progress=False)
    assert rollout.length == result.lengths[2] and rollout.crash == "divider"
    assert len(rollout.frames) == rollout.length + 1
    assert rollout.plans.shape == (rollout.length, 20)
    html = rollout.animate(every=10).data
    assert "<script" in html


def test_recorded_paths_are_where_each_bird_flew_and_change_no_episode(midpoint_policy):
    plain = evaluate(midpoint_policy, "hard", 6, seed=3, progress=False)
    recorded = evaluate(midpoint_policy, "hard", 6, seed=3, progress=False, record_paths=True)
    assert plain.paths is None
    assert recorded.lengths.tolist() == plain.lengths.tolist() and recorded.crashes == plain.crashes
    # One episode flown alone by record_rollout takes the same path (the grader's figure draws the expert's so).
    np.testing.assert_allclose(record_rollout(midpoint_policy, "hard", seed=3, episode=4, render=False).path,
                               recorded.paths[4])
    for path, length in zip(recorded.paths, recorded.lengths):
        assert path.shape == (length + 1, 2)  # the start, then one position per step
        assert np.all(np.diff(path[:, 0]) > 0)  # the bird only moves forward
    for crash, kind, ending in zip(recorded.crashes, recorded.crash_pipe_kinds, recorded.episode_endings()):
        assert ending == ("survived" if crash is None else "double: divider" if crash == "divider" and kind == "double"
                          else ending)
        assert (ending == "survived") == (crash is None) and ending.startswith("double") == (kind == "double")
    assert recorded.endings() == plain.endings()
