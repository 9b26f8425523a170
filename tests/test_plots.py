"""The notebooks' figures draw headless (Agg) from small stand-ins, and the progress bars close at their end."""

import base64
import os
import re

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from flappy import EvalResult, evaluate, plots  # noqa: E402
from flappy.demos import Demos  # noqa: E402
from flappy.expert import DOUBLE_COMMIT_DISTANCE  # noqa: E402
from flappy.layout import DOUBLE_GAP_OFFSET  # noqa: E402
from flappy.physics import MAX_STEPS  # noqa: E402
from flappy.training import TrainConfig, train  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    import matplotlib.pyplot as plt

    yield
    plt.close("all")


def _titles(fig) -> str:
    texts = [ax.get_title() for ax in fig.axes]
    if fig._suptitle is not None:
        texts.append(fig._suptitle.get_text())
    return " | ".join(texts)


@pytest.fixture
def double_pipe_demos():
    """120 states just before a double pipe (midpoint 0.5), half the chunks to each gap."""
    rng = np.random.default_rng(0)
    n = 120
    distance = rng.uniform(DOUBLE_COMMIT_DISTANCE - 0.05, DOUBLE_COMMIT_DISTANCE, n)
    states = np.stack([distance, np.full(n, 0.5 + DOUBLE_GAP_OFFSET), np.full(n, 0.5 - DOUBLE_GAP_OFFSET),
                       np.full(n, 0.5)], axis=1).astype(np.float32)
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
    actions = (0.5 + sign * DOUBLE_GAP_OFFSET * np.linspace(0.2, 1.0, 20)[None]).astype(np.float32)
    return Demos(states, actions, np.zeros(n, dtype=np.int64), "hard", 0)


class Midpoint(torch.nn.Module):
    """BC's answer at a double pipe: the mean of the two gaps."""

    def forward(self, states):
        return ((states[:, 1:2] + states[:, 2:3]) / 2).expand(-1, 20)


class EitherGap(torch.nn.Module):
    """A sampler that picks gap 1 or gap 2 at random, like a working flow-matching policy."""

    def forward(self, states):
        up = torch.rand(len(states), 1) < 0.5
        return torch.where(up, states[:, 1:2], states[:, 2:3]).expand(-1, 20)


def _result(lengths, crashes, kinds) -> EvalResult:
    return EvalResult(mode="hard", seed=0, lengths=np.array(lengths), crashes=list(crashes),
                      crash_pipe_kinds=list(kinds))


@pytest.fixture
def results():
    bc = _result([200] * 8 + [500, 1000], ["divider"] * 7 + ["pipe", "floor", None],
                 ["double"] * 8 + ["single", None])
    expert = _result([1000] * 10, [None] * 10, [None] * 10)
    return {"BC on hard": bc, "expert on hard": expert}


def test_chunks_at_a_double_pipe_with_bold_prediction_and_final_target_histogram(double_pipe_demos):
    fig = plots.plot_chunks_at_double_pipe(double_pipe_demos, predict=Midpoint(), label="BC prediction")
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    lines, hist = fig.axes
    assert max(line.get_linewidth() for line in lines.get_lines()) >= 2  # BC drawn bold
    assert "where the chunks end" in hist.get_title()
    assert "BC prediction ends at the divider in 100%" in _titles(fig)
    assert len(plots.plot_chunks_at_double_pipe(double_pipe_demos, histogram=False).axes) == 1


def test_does_more_data_rescue_bc(results):
    study = {100: results["BC on hard"], 1000: _result([196] * 10, ["divider"] * 10, ["double"] * 10)}
    fig = plots.plot_bc_data_study(study)
    assert len(fig.axes) == 2
    assert "Does more data rescue BC? No" in _titles(fig)
    assert "trained on 1,000 episodes it ends 100% of its episodes on the divider" in _titles(fig)


def test_crash_causes_by_pipe(results):
    assert plots.crash_counts_by_pipe(results["BC on hard"]) == {
        "survived": 1, "single": 1, "double: divider": 7, "double: other": 1}
    fig = plots.plot_crash_causes(results, by_pipe=True)
    assert "BC on hard: 9 crashes, 8 at double pipes (7 on the divider), 1 at single pipes" in _titles(fig)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == list(results)
    assert isinstance(plots.plot_crash_causes(results), Figure)


def test_samples_at_a_state_with_bc_overlaid(double_pipe_demos):
    state = double_pipe_demos.states[0]
    fig = plots.plot_samples_at_state(EitherGap(), state, n=50, bc=Midpoint())
    title = fig.axes[0].get_title()
    assert "0% at the divider" in title and "ending at the divider" in title
    assert any(line.get_label() == "BC's one answer" and line.get_linewidth() >= 2.5
               for line in fig.axes[0].get_lines())


def test_num_steps_study_says_what_it_shows():
    one = _result([200] * 10, ["divider"] * 10, ["double"] * 10)
    good = _result([1000] * 10, [None] * 10, [None] * 10)
    fig = plots.plot_num_steps([(1, one, 0.5), (5, good, 1.0), (20, good, 3.0)])
    assert "1 Euler step lands on the mean: 10 of 10 episodes end on the divider" in fig.axes[0].get_title()
    assert "5-20 steps choose a gap" in fig.axes[0].get_title()
    neutral = plots.plot_num_steps([(1, good, 0.5), (20, good, 3.0)])
    assert neutral.axes[0].get_title().startswith("Episode length and evaluation time")


def _embedded_pngs(html: str) -> list[bytes]:
    return [base64.b64decode(frame) for frame in re.findall(r'"(iVBORw0KGgo[A-Za-z0-9+/=]*)"', html)]


def test_animation_is_self_contained_small_and_keeps_its_title():
    from matplotlib.image import imread

    from flappy import Expert, record_rollout
    from flappy.render import ANIMATION_WIDTH, HEIGHT, WIDTH

    rollout = record_rollout(Expert(seed=0), "hard", seed=0, episode=0, max_steps=320)  # P2's rollout's length
    title = "flow matching <through> the first double pipes"
    html = rollout.animate(every=2, title=title).data
    assert not re.search(r"https?:|src=\"//|url\(|@import", html), "the player fetches nothing from the network"
    assert len(html) < 150_000, f"{len(html)} bytes for a rollout of {rollout.length} steps"
    frames = _embedded_pngs(html)
    assert len(frames) == len(rollout.frames[::2]) == 161
    for shown, frame in ((frames[0], rollout.frames[0]), (frames[-1], rollout.frames[-1])):
        decoded = imread(__import__("io").BytesIO(shown), format="png")[..., :3]
        assert np.array_equal(np.round(decoded * 255).astype(np.uint8), frame)
    scale = round(ANIMATION_WIDTH / WIDTH)
    assert f'width="{scale * WIDTH}" height="{scale * HEIGHT}"' in html  # scaled up whole, pixels kept crisp
    assert "image-rendering:pixelated" in html
    assert "flow matching &lt;through&gt; the first double pipes" in html


def test_a_png_of_many_colours_is_refused():
    from flappy.render import png_bytes

    noise = np.random.default_rng(0).integers(0, 256, size=(32, 32, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="at most 256"):
        png_bytes(noise)


# -- progress bars: a finished bar is closed at its real total (never red in a notebook) --------------


class _Bars:
    """Stands in for tqdm.auto.tqdm and keeps every bar made."""

    def __init__(self):
        self.made = []
        from tqdm import tqdm as base

        bars = self

        class Recording(base):
            def __init__(self, *args, **kwargs):
                kwargs["file"] = open(os.devnull, "w")
                super().__init__(*args, **kwargs)
                bars.made.append(self)

        self.cls = Recording


@pytest.fixture
def bars(monkeypatch):
    recorded = _Bars()
    monkeypatch.setattr("tqdm.auto.tqdm", recorded.cls)
    return recorded


def test_evaluation_bar_ends_at_its_total_when_every_episode_crashes_early(bars, midpoint_policy):
    result = evaluate(midpoint_policy, "hard", n_episodes=4, seed=0, progress=True)
    assert result.lengths.max() < MAX_STEPS  # every episode hits the divider long before step 1000
    (bar,) = bars.made
    assert bar.n == bar.total == result.lengths.max()
    assert bar.disable  # tqdm marks a closed bar disabled


def test_evaluation_bar_is_closed_when_the_policy_raises(bars, midpoint_policy):
    calls = []

    def failing(states):
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("boom")
        return midpoint_policy(states)

    with pytest.raises(RuntimeError, match="boom"):
        evaluate(failing, "hard", n_episodes=2, seed=0, progress=True)
    (bar,) = bars.made
    assert bar.n == bar.total == 30 and bar.disable  # three chunks of 10 steps, then closed


def _loss_that_breaks_after(steps: int):
    """An MSE loss that raises at its call number ``steps + 1``."""
    calls = []

    def loss(policy, states, actions):
        calls.append(1)
        if len(calls) > steps:
            raise RuntimeError("loss broke")
        return ((policy(states) - actions) ** 2).mean()

    return loss


def test_training_bar_is_closed_when_the_loss_raises(bars):
    model, loss = torch.nn.Linear(4, 20), _loss_that_breaks_after(5)

    with pytest.raises(RuntimeError, match="loss broke"):
        train(model, loss, torch.zeros(16, 4), torch.zeros(16, 20), TrainConfig(steps=50, warmup_steps=0,
                                                                                 batch_size=4))
    (bar,) = bars.made
    assert bar.n == bar.total == 5 and bar.disable


# -- progress labels: what is done, in the unit it is done in ---------------------------------------


class _Handle:
    def __init__(self):
        self.shown = []

    def update(self, obj):
        self.shown.append(obj.data)


@pytest.fixture
def notebook_lines(monkeypatch):
    """The closing lines the bars leave in a notebook, as a list that fills as bars close."""
    import IPython.display
    from tqdm.notebook import tqdm as notebook_tqdm

    handle = _Handle()
    monkeypatch.setattr("tqdm.auto.tqdm", notebook_tqdm)
    monkeypatch.setattr(IPython.display, "display", lambda *args, **kwargs: handle)
    return handle.shown


def test_evaluation_and_collection_say_how_many_episodes(notebook_lines, midpoint_policy):
    from flappy.demos import collect_demos

    collect_demos("hard", n_episodes=3, seed=5, cache=False)
    collect_demos("hard", n_episodes=1, seed=5, rule="upper", cache=False)
    evaluate(midpoint_policy, "hard", n_episodes=4, seed=0)
    assert [re.sub(r"in [0-9.]+ s", "in T s", line) for line in notebook_lines] == [
        "collecting 3 hard demonstrations: 3 episodes in T s",
        "collecting 1 hard demonstration of the upper-gap expert: 1 episode in T s",
        "evaluating on hard: 4 episodes in T s"]


def test_training_says_its_steps_and_where_it_stopped(notebook_lines):
    model, loss = torch.nn.Linear(4, 20), _loss_that_breaks_after(5)

    config = TrainConfig(steps=3, warmup_steps=0, batch_size=4)
    train(model, loss, torch.zeros(16, 4), torch.zeros(16, 20), config, desc="training the 2-D flow")
    with pytest.raises(RuntimeError):
        train(model, loss, torch.zeros(16, 4), torch.zeros(16, 20), TrainConfig(steps=50, warmup_steps=0,
                                                                                   batch_size=4))
    assert [re.sub(r"[0-9.]+ s$", "T s", line) for line in notebook_lines] == [
        "training the 2-D flow: 3 steps in T s", "training: stopped at 2 of 50 steps after T s"]
