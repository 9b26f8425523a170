import numpy as np
import pytest

from flappy import demos as demos_module
from flappy.demos import cache_dir, collect_demos


def test_shapes_dtypes_and_episode_boundaries():
    d = collect_demos("hard", n_episodes=3, seed=0, progress=False)
    assert d.states.dtype == np.float32 and d.actions.dtype == np.float32
    assert d.states.shape == (len(d), 4) and d.actions.shape == (len(d), 20)
    assert d.n_episodes == 3 and len(d) == 3000  # the expert survives every step
    np.testing.assert_array_equal(d.episode_starts, [0, 1000, 2000])
    assert np.all((d.actions >= 0) & (d.actions <= 1))


def test_demos_are_bimodal_at_double_pipes_in_hard_mode_only():
    hard = collect_demos("hard", n_episodes=20, seed=0, progress=False)
    s = hard.states
    at_double = (s[:, 1] != s[:, 2]) & (s[:, 0] > 0.05) & (s[:, 0] < 0.2)
    offset = hard.actions[at_double, 0] - (s[at_double, 1] + s[at_double, 2]) / 2
    assert (offset > 0.1).mean() > 0.3 and (offset < -0.1).mean() > 0.3
    assert np.all(np.abs(offset) > 0.1)  # nobody aims at the divider
    easy = collect_demos("easy", n_episodes=3, seed=0, progress=False)
    assert np.all(easy.states[:, 1] == easy.states[:, 2])


def test_second_call_loads_from_the_cache(monkeypatch):
    first = collect_demos("easy", n_episodes=2, seed=11, progress=False)
    monkeypatch.setattr(demos_module, "_collect", lambda *a: pytest.fail("collected again"))
    second = collect_demos("easy", n_episodes=2, seed=11, progress=False)
    np.testing.assert_array_equal(first.actions, second.actions)
    assert not list(cache_dir().glob("*.tmp*"))


def test_a_damaged_cache_file_is_collected_again():
    collect_demos("easy", n_episodes=1, seed=12, progress=False)
    (path,) = cache_dir().glob("demos-easy-random-n1-seed12-*.npz")
    path.write_bytes(b"not a zip file")
    with pytest.warns(UserWarning, match="unreadable demo cache"):
        d = collect_demos("easy", n_episodes=1, seed=12, progress=False)
    assert len(d) == 1000
    assert collect_demos("easy", n_episodes=1, seed=12, progress=False).states.shape == (1000, 4)


def test_different_seeds_differ_and_bad_arguments_fail():
    a = collect_demos("hard", n_episodes=1, seed=0, progress=False, cache=False)
    b = collect_demos("hard", n_episodes=1, seed=1, progress=False, cache=False)
    assert not np.array_equal(a.states, b.states)
    with pytest.raises(ValueError, match="unknown mode"):
        collect_demos("medium", 1)
    with pytest.raises(ValueError, match="n_episodes"):
        collect_demos("easy", 0)


def test_prepare_demos_collects_what_is_missing_once(monkeypatch):
    from flappy.demos import cache_path, prepare_demos

    specs = [("easy", 2, 13, "random"), ("hard", 1, 13, "upper")]
    assert prepare_demos(specs, progress=False) == [cache_path(*spec) for spec in specs]
    assert all(cache_path(*spec).is_file() for spec in specs)
    monkeypatch.setattr(demos_module, "_collect", lambda *a: pytest.fail("collected again"))
    prepare_demos(specs, progress=False)


def _collections_in(notebook_path) -> set:
    """``(mode, n_episodes, seed, rule)`` of every ``collect_demos(...)`` call in the notebook's code cells, and
    of every ``dagger_demos(setting)`` and ``start_of_dagger(setting=...)`` (Problem 3's expert's demonstrations).

    Arguments may be literals, constants of ``flappy.recipes`` or the variable of an
    enclosing ``for`` loop over a literal tuple; anything else fails the test, which
    then asks for the set to be added to ``LESSON_DEMOS`` by hand.
    """
    import ast
    import itertools
    import json

    from flappy import recipes
    from flappy.notebook_loader import without_ipython_syntax

    found = set()
    for cell in json.loads(notebook_path.read_text())["cells"]:
        if cell["cell_type"] != "code":
            continue
        tree = ast.parse(without_ipython_syntax("".join(cell["source"])))
        loops = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                loops[node.target.id] = node.iter

        def values(node):
            if isinstance(node, ast.Name) and node.id in loops:
                return list(ast.literal_eval(loops[node.id]))
            if isinstance(node, ast.Name):
                assert hasattr(recipes, node.id), f"{notebook_path.name}: collect_demos argument {node.id} unknown"
                return [getattr(recipes, node.id)]
            return [ast.literal_eval(node)]

        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) == "collect_demos":
                args = dict(zip(("mode", "n_episodes", "seed", "rule"), node.args))
                args.update({k.arg: k.value for k in node.keywords})
                options = [values(args[name]) if name in args else [default]
                           for name, default in (("mode", "hard"), ("n_episodes", 100), ("seed", 0), ("rule", "random"))]
                found.update(itertools.product(*options))
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") in ("dagger_demos", "start_of_dagger"):
                given = {k.arg: k.value for k in node.keywords}
                if node.func.id == "dagger_demos" and node.args:
                    given["setting"] = node.args[0]
                for setting in values(given["setting"]) if "setting" in given else ["hard"]:
                    found.add((setting, recipes.DEMO_EPISODES, recipes.DEMO_SEED, recipes.DAGGER_RULE))
    return found


def test_the_lesson_demos_are_every_set_the_notebooks_collect():
    from autograder.course.paths import NOTEBOOKS, source_notebook
    from flappy.recipes import LESSON_DEMOS

    collected = set().union(*(_collections_in(source_notebook(name)) for name in NOTEBOOKS))
    assert ("hard", 1000, 0, "random") in collected  # the parser sees the data study's loop
    assert collected == set(LESSON_DEMOS)
