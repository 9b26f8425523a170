"""Task 1 of P3: label_with_expert gives the expert's chunk at every state a learner visited."""

from __future__ import annotations

import dataclasses

import numpy as np

from flappy.public_checks import library_object, points


def visited_states(learner_rule: str = "lower", beta: float = 0.3, seed: int = 11, limit: int | None = 400):
    """A learner's visited states for the checks: a lower-gap flier, taken over now and then by the upper expert.

    Its states leave the upper-gap expert's own path at every double pipe, as a real learner's do.
    """
    from flappy import Expert
    from flappy.dagger import Visited, collect_visited

    visited = collect_visited(Expert(seed, learner_rule), Expert(0, "upper"), "hard", n_episodes=2, beta=beta,
                              seed=seed, progress=False)
    if limit is None:
        return visited
    rows = np.sort(np.random.default_rng(seed).choice(len(visited), size=min(limit, len(visited)), replace=False))
    fields = {f.name: getattr(visited, f.name) for f in dataclasses.fields(Visited)}
    return Visited(**{k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in fields.items()})


def tilt_visited_states(seed: int = 5):
    """A learner's visited states in the tilt setting: a constant push that tips the bird, now and then
    corrected by the balancing expert. Its tilts leave the demonstrations' patch around level."""
    from flappy import BalancingExpert
    from flappy.dagger import collect_visited

    def pushing(states):
        return np.full((len(states), 20), 0.46, dtype=np.float32)

    return collect_visited(pushing, BalancingExpert(0), "tilt", n_episodes=2, beta=0.3, seed=seed, progress=False)


def labels_of(defs, expert_fields: dict, visited, expert: str = "Expert"):
    """The student's labels for ``visited``, with the expert (the library's ``expert``, built from
    ``expert_fields``) and the states built where the student's code runs."""
    expert = library_object(defs, expert, **expert_fields)
    fields = {f.name: getattr(visited, f.name) for f in dataclasses.fields(visited)}
    return np.asarray(defs.label_with_expert(expert, library_object(defs, "Visited", **fields)))


def mismatch(got: np.ndarray, visited, expected: np.ndarray, who: str) -> str | None:
    """Why ``got`` is not ``expected`` (the labels of ``who``), in a student's words, or None when it is."""
    if got.shape != expected.shape:
        return (f"label_with_expert returned shape {got.shape} for {len(visited)} visited states; it must return "
                f"({len(visited)}, 20): one chunk of 20 per state")
    if np.allclose(got, expected, atol=1e-5):
        return None
    if np.allclose(got, visited.chunks, atol=1e-5):
        return ("label_with_expert returned the chunks the learner itself flew (visited.chunks); DAgger's labels "
                "are what the expert would have done at those states: ask the expert")
    wrong = np.flatnonzero(np.abs(got - expected).max(axis=1) > 1e-5)
    return (f"label_with_expert's chunks differ from those of {who} at {len(wrong)} of {len(visited)} visited states "
            f"(the first at row {wrong[0]}): each row must be the chunk the expert plans at that row's layout, "
            "bird position and state: expert.plan_at(layout, bird_x, states)")


@points(1)
def check_one_float32_chunk_per_state(defs):
    visited = visited_states(limit=50)
    got = labels_of(defs, {"seed": 0, "rule": "upper"}, visited)
    assert got.shape == (len(visited), 20), (
        f"label_with_expert returned shape {got.shape} for {len(visited)} visited states; expected "
        f"({len(visited)}, 20)")
    assert got.dtype == np.float32, f"label_with_expert returned dtype {got.dtype}; expected float32 (np.float32)"


def query_starts(visited) -> np.ndarray:
    """Rows where a new chunk began: the policy (or the expert) was asked there, shape (N,) bool."""
    new_chunk = np.any(visited.chunks[1:] != visited.chunks[:-1], axis=1) | (visited.episode[1:] != visited.episode[:-1])
    return np.r_[True, new_chunk]


@points(1)
def check_the_experts_own_choice_where_it_chose(defs):
    visited = visited_states(limit=None)  # every step, in order: a query's ten steps share its chunk
    got = labels_of(defs, {"seed": 0, "rule": "upper"}, visited)
    if got.shape != (len(visited), 20):
        raise AssertionError(f"label_with_expert returned shape {got.shape}; expected ({len(visited)}, 20)")
    if np.allclose(got, visited.chunks, atol=1e-5):
        raise AssertionError("label_with_expert returned the chunks the learner itself flew (visited.chunks); "
                             "DAgger's labels are what the expert would have done at those states: ask the expert")
    # Where the expert took over, the chunk flown is the one it planned right there: its label.
    chose = np.flatnonzero(visited.expert_in_control & query_starts(visited))
    wrong = chose[np.abs(got[chose] - visited.chunks[chose]).max(axis=1) > 1e-5]
    assert not len(wrong), (
        f"at {len(wrong)} of the {len(chose)} states where the expert itself chose the chunk, label_with_expert "
        f"gives another one (the first at row {wrong[0] if len(wrong) else 0}): each row must be the chunk the "
        "expert plans at that row's course and bird position")


CHECKS = [check_one_float32_chunk_per_state, check_the_experts_own_choice_where_it_chose]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("label_with_expert",)
