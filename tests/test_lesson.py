"""The physics must carry the lesson: the mean of the two gaps is a wall."""

import numpy as np
import pytest

from flappy import Expert, FlappyEnv, evaluate
from flappy.env import ACTION_CHUNK, DT, EXECUTE_STEPS, SPEED
from flappy.expert import DOUBLE_COMMIT_DISTANCE


def test_aiming_at_the_midpoint_hits_the_divider_of_the_first_double_pipe(midpoint_policy):
    result = evaluate(midpoint_policy, "hard", n_episodes=20, seed=0, progress=False)
    assert set(result.crashes) == {"divider"}
    assert set(result.pipes_passed) == {1}  # the single pipe before it was passed


@pytest.mark.parametrize("policy_name", ["upper_gap_policy", "lower_gap_policy"])
def test_aiming_at_either_gap_passes_the_double_pipes(policy_name, request):
    result = evaluate(request.getfixturevalue(policy_name), "hard", n_episodes=20, seed=0, progress=False)
    assert result.mean == 1000


def test_in_easy_mode_the_midpoint_is_the_gap(midpoint_policy):
    assert evaluate(midpoint_policy, "easy", n_episodes=20, seed=0, progress=False).mean == 1000



STEP = SPEED * DT  # course units flown per step
# Pipes stand a whole number of queries apart, so a query falls just before the commitment.
COMMIT_QUERY = round(DOUBLE_COMMIT_DISTANCE + STEP / 2, 2)


def _hesitating_policy(head_start, switch_at):
    """Aims at the midpoint (+ ``head_start`` toward the upper gap) from the commitment until
    the pipe is ``switch_at`` away, then straight at the upper gap: a late escape at full thrust."""
    ahead = STEP * np.arange(1, ACTION_CHUNK + 1)

    def policy(states):
        mid = ((states[:, 1] + states[:, 2]) / 2)[:, None]
        distance = states[:, :1] - ahead[None]
        hesitate = np.where(distance < COMMIT_QUERY, mid + head_start, mid)
        return np.where(distance > switch_at, hesitate, states[:, 1:2]).astype(np.float32)

    return policy


@pytest.mark.parametrize("head_start", [0.0, 0.04, 0.08])
def test_one_chunk_spent_between_the_gaps_is_too_late_to_escape(head_start):
    """The next query comes 10 steps after the commitment: by then neither gap can be reached."""
    switch_at = COMMIT_QUERY - EXECUTE_STEPS * STEP
    result = evaluate(_hesitating_policy(head_start, switch_at), "hard", n_episodes=10, seed=0, progress=False)
    assert set(result.crashes) == {"divider"}, result.summary()


def test_leaving_at_the_commitment_is_in_time():
    assert evaluate(_hesitating_policy(0.0, COMMIT_QUERY), "hard", n_episodes=10, seed=0, progress=False).mean == 1000

def _observations(expert, seed, steps=400):
    env = FlappyEnv("hard")
    obs, _ = env.reset(seed=seed)
    seen, positions = [obs], [env.bird_position[0]]
    for _ in range(steps):
        obs, *_ = env.step(expert.plan(env)[0])
        seen.append(obs)
        positions.append(env.bird_position[0])
    return np.array(seen), np.array(positions), env.layout


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_state_before_a_double_pipe_does_not_reveal_the_choice(seed):
    """An expert bound for the upper gap and one bound for the lower gap look the same until commitment."""
    up, x, layout = _observations(Expert(rule="upper"), seed)
    down, _, _ = _observations(Expert(rule="lower"), seed)
    first_double = layout.pipes[1]
    before = x < first_double.left - DOUBLE_COMMIT_DISTANCE
    np.testing.assert_array_equal(up[before], down[before])
    after = (x > first_double.left) & (x < first_double.right)
    assert np.all(up[after, 3] > first_double.midpoint) and np.all(down[after, 3] < first_double.midpoint)


def test_the_random_expert_picks_each_gap_half_the_time():
    from flappy.layout import generate_layout

    expert = Expert(seed=0)
    picks = np.concatenate([expert.choices(generate_layout("hard", k))[1::2] for k in range(200)])
    assert 0.45 < picks.mean() < 0.55
    assert np.array_equal(expert.choices(generate_layout("hard", 3)), Expert(seed=0).choices(generate_layout("hard", 3)))
    assert Expert(rule="upper").choices(generate_layout("hard", 3)).sum() == 0


def test_expert_survives_a_short_check():
    for mode in ("easy", "hard"):
        assert evaluate(Expert(0), mode, n_episodes=10, seed=1, progress=False).mean >= 995


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["easy", "hard"])
@pytest.mark.parametrize("rule", ["random", "upper"])
def test_expert_survives_50_episodes(mode, rule):
    result = evaluate(Expert(0, rule=rule), mode, n_episodes=50, seed=0, progress=False)
    assert result.mean >= 995, result.summary()
