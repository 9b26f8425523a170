"""A catalogue of student submissions: known bugs and correct variants, with the points each must get.

Every entry edits the reference solution (the answer cells of ``source/hw1``) by
exact text replacement, so the catalogue follows the source: an edit whose text is
no longer found fails loudly instead of silently testing nothing.

``points`` lists only the tasks the entry changes; every other task keeps full marks.
The end-to-end tasks (``test_bc_easy``, ``test_fm_hard``) are graded by behaviour, so
their expected points are what the measured runs gave. One Euler step too many and
tau + dt still fly the hard course, worse than the reference (884 and 869 against 960
on the grading courses; 16 and 13 of 50 episodes crashed, all at a double pipe's edge:
the samples overshoot or lag) but above the pass mark, so they lose only the
points of ``test_fm_sample``. A missing clamp flies too (the samples stay inside
[0, 1]), and so does an interpolate that reuses one batch of noise on every call; any
other wrong interpolate or loss trains a policy that crashes. A part that is wrong but
still flies loses only the points of its own task.

Problem 3's two end-to-end tasks, measured with the grader's loop (training seed 0, the
grading courses): in the tilt setting the reference flies 1000; every entry whose data are
not labels at the learner's own states tips over there (the expert's own path 73, no expert
at all 60, the learner's own chunks 104, a random-gap or upper-gap expert of its own 55 and
61), while on the hard course the expert's path and the call without the states still fly
1000. The beta bugs, new data first and the correct variants fly 1000 in both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.paths import P3_NOTEBOOK as P3
from autograder.course.paths import SOURCE_DIR
from autograder.course.tasks import TASKS


@dataclass(frozen=True)
class Submission:
    name: str
    notebook: str
    edits: tuple  # ((cell grade_id, old text, new text), ...)
    points: dict = field(default_factory=dict)  # grade_id -> expected points where not full marks
    note: str = ""

    def expected(self) -> dict[str, float]:
        return {t.grade_id: self.points.get(t.grade_id, t.points) for t in TASKS.values() if t.notebook == self.notebook}

    def write(self, folder: Path) -> Path:
        """Write the edited notebook into ``folder`` under its course name; returns its path."""
        notebook = json.loads((SOURCE_DIR / self.notebook).read_text())
        cells = {c["metadata"].get("nbgrader", {}).get("grade_id"): c for c in notebook["cells"]}
        for grade_id, old, new in self.edits:
            cell = cells[grade_id]
            source = "".join(cell["source"])
            if source.count(old) != 1:
                raise ValueError(f"{self.name}: the text to edit occurs {source.count(old)} times in cell {grade_id}")
            cell["source"] = source.replace(old, new)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / self.notebook
        path.write_text(json.dumps(notebook, indent=1))
        return path


def _p2(name, cell, old, new, note="", **points):
    return Submission(name, P2, ((cell, old, new),), points, note)


def _p1(name, cell, old, new, note="", **points):
    return Submission(name, P1, ((cell, old, new),), points, note)


def _p3(name, cell, old, new, note="", **points):
    return Submission(name, P3, ((cell, old, new),), points, note)


NOISE = "        noise = torch.randn_like(x1)\n"
LERP = "        x_t = t * x1 + (1.0 - t) * noise\n"
LOOP = "        for i in range(self.num_steps):\n"
TAU = "            tau = torch.full((batch,), i * dt, device=state.device)\n"
START = "        x = torch.randn(batch, self.action_dim, device=state.device)\n"
STEP = "            x = x + dt * model(x, state, tau)\n"
END = "        return x.clamp(0.0, 1.0)\n"
LOSS_T = "    t = torch.rand(actions.shape[0], device=actions.device)\n"
LOSS = "    return F.mse_loss(policy.model(x_t, states, t), velocity)\n"
LABELS = "        labels[rows] = expert.plan_at(visited.layout(key), visited.bird_x[rows], visited.states[rows])\n"
LABEL_BODY = ("    labels = np.zeros((len(visited), ACTION_CHUNK), dtype=np.float32)\n"
              "    for key in np.unique(visited.layout_keys):\n        rows = visited.layout_keys == key\n" + LABELS
              + "    return labels\n")
AGGREGATE = "    return np.concatenate([states, new_states]), np.concatenate([actions, new_actions])\n"
BETA = "    beta = config.beta0 * config.beta_decay ** iteration\n"
FLY = "    visited = collect_visited(policy, expert, config.mode, config.episodes_per_iteration, beta,\n"
ITERATION = (BETA + FLY + "                              config.rollout_seed(iteration))\n"
             "    return aggregate(states, actions, visited.states, label_with_expert(expert, visited))\n")

BUGS = [
    # -- sample ----------------------------------------------------------------
    _p2("off_by_one_loop", "fm_schedule", LOOP, "        for i in range(self.num_steps + 1):\n",
        "one Euler step too many", test_fm_sample=2),
    _p2("tau_plus_dt", "fm_schedule", TAU, TAU.replace("i * dt", "(i + 1) * dt"),
        "queries the model one step late", test_fm_sample=3),
    _p2("while_tau_below_one", "fm_schedule", LOOP + TAU + STEP,
        "        tau_value = 0.0\n        while tau_value < 1.0:\n"
        "            tau = torch.full((batch,), tau_value, device=state.device)\n" + STEP
        + "            tau_value += dt\n",
        "a while loop on the summed time: one step too many for num_steps = 10 (right for 20, as graded)",
        test_fm_sample=2),
    _p2("missing_device", "fm_schedule", START, "        x = torch.randn(batch, self.action_dim)\n",
        "noise created on the default device", test_fm_sample=3),
    _p2("missing_clamp", "fm_schedule", END, "        return x\n",
        "unclamped, but the samples stay inside [0, 1] in flight", test_fm_sample=2),
    _p2("clamp_every_step", "fm_schedule", STEP + END, STEP + "            x = x.clamp(0.0, 1.0)\n        return x\n",
        "clamps inside the loop", test_fm_sample=3),
    _p2("rand_start", "fm_schedule", START, START.replace("torch.randn", "torch.rand"),
        "starts from U(0, 1) instead of N(0, I)", test_fm_sample=3),
    # -- interpolate -----------------------------------------------------------
    _p2("rand_noise", "fm_schedule", NOISE, NOISE.replace("randn_like", "rand_like"),
        "uniform noise in interpolate", test_fm_interpolate=2, test_fm_hard=0),
    _p2("swapped_noise_and_data", "fm_schedule", LERP, "        x_t = t * noise + (1.0 - t) * x1\n",
        "tau = 1 is noise", test_fm_interpolate=1, test_fm_hard=0),
    _p2("velocity_sign", "fm_schedule", "        return x_t, x1 - noise\n", "        return x_t, noise - x1\n",
        "velocity points to the noise", test_fm_interpolate=2, test_fm_hard=0),
    _p2("shared_noise", "fm_schedule", NOISE, "        noise = torch.randn_like(x1[:1]).expand_as(x1)\n",
        "one noise row for the whole batch", test_fm_interpolate=2, test_fm_hard=0),
    _p2("unbroadcast_tau", "fm_schedule", "        t = t.reshape(-1, 1)\n", "",
        "tau (B,) times x1 (B, 20) without a trailing axis: interpolate raises, and the loss is not blamed",
        test_fm_interpolate=0, test_fm_hard=0),
    _p2("noise_not_resampled", "fm_schedule", NOISE,
        "        if getattr(self, '_noise', None) is None or self._noise.shape != x1.shape:\n"
        "            self._noise = torch.randn_like(x1)\n        noise = self._noise\n",
        "the same noise on every call: the network sees 256 noises only, yet flies (46 of the 50 grading "
        "courses to the end): its preconditioning carries any noise, so only interpolate's check finds it",
        test_fm_interpolate=2),
    # -- loss ------------------------------------------------------------------
    _p2("rand_vs_randn_tau", "fm_loss", LOSS_T, LOSS_T.replace("torch.rand(", "torch.randn("),
        "tau drawn from N(0, 1)", test_fm_loss=2, test_fm_hard=0),
    _p2("fixed_tau", "fm_loss", LOSS_T, "    t = torch.full((actions.shape[0],), 0.5, device=actions.device)\n",
        "always tau = 0.5", test_fm_loss=2, test_fm_hard=0),
    _p2("one_tau_per_batch", "fm_loss", LOSS_T, "    t = torch.rand(1, device=actions.device).expand(actions.shape[0])\n",
        "one tau for the whole batch", test_fm_loss=2, test_fm_hard=0),
    _p2("sum_not_mean", "fm_loss", LOSS, LOSS.replace("velocity)", "velocity, reduction='sum')"),
        "sums the squared errors", test_fm_loss=2),
    _p2("loss_against_x1", "fm_loss", LOSS, LOSS.replace("velocity)", "actions)"),
        "regresses the clean actions, not the velocity", test_fm_loss=2, test_fm_hard=0),
    # -- P1 --------------------------------------------------------------------
    _p1("no_sigmoid", "bc_policy", "            nn.Sigmoid(),\n", "",
        "raw outputs (they happen to stay in range on easy)", test_bc_policy=2),
    _p1("two_layers", "bc_policy", "            nn.Linear(hidden_dim, hidden_dim),\n            nn.ReLU(),\n", "",
        "a 2-layer MLP", test_bc_policy=2),
    _p1("bc_sum_loss", "bc_loss", "F.mse_loss(policy(states), actions)",
        "F.mse_loss(policy(states), actions, reduction='sum')", "sums the squared errors", test_bc_loss=1),
    _p1("bc_l1_loss", "bc_loss", "F.mse_loss(policy(states), actions)", "F.l1_loss(policy(states), actions)",
        "absolute instead of squared error", test_bc_loss=1),
    # -- P3 --------------------------------------------------------------------
    _p3("labels_from_the_learner", "dagger_label", LABEL_BODY, "    return visited.chunks\n",
        "the learner's own chunks as labels: DAgger learns nothing new", test_dagger_label=1, test_dagger_hard=0,
        test_dagger_tilt=0),
    _p3("random_expert_labels", "dagger_label", LABELS,
        "        from flappy import Expert\n"
        "        labels[rows] = Expert(seed=0).plan_at(visited.layout(key), visited.bird_x[rows], visited.states[rows])\n",
        "labels from a random-gap expert of its own",
        test_dagger_label=1, test_dagger_hard=0, test_dagger_tilt=0),
    _p3("upper_expert_of_its_own", "dagger_label", LABELS,
        "        from flappy import Expert\n"
        "        labels[rows] = Expert(0, 'upper').plan_at(visited.layout(key), visited.bird_x[rows], visited.states[rows])\n",
        "right labels on the course's expert, but not from the expert it is given: height chunks for the tilt",
        test_dagger_label=2, test_dagger_tilt=0),
    _p3("only_the_last_iteration", "dagger_aggregate", AGGREGATE, "    return new_states, new_actions\n",
        "keeps only the newest labels; the learner still flies the hard course on 2 episodes of its own states, "
        "but with the tilt its second learner crashes early and hands back fewer pairs than it was given",
        test_dagger_aggregate=0, test_dagger_tilt=0),
    _p3("new_data_first", "dagger_aggregate", AGGREGATE,
        "    return np.concatenate([new_states, states]), np.concatenate([new_actions, actions])\n",
        "the right data in the wrong order", test_dagger_aggregate=0),
    _p3("beta_never_decays", "dagger_iteration", BETA, "    beta = config.beta0\n",
        "the expert keeps half of the queries: right at iteration 0 only", test_dagger_iteration=1),
    _p3("labels_without_the_states", "dagger_label", LABELS,
        "        labels[rows] = expert.plan_at(visited.layout(key), visited.bird_x[rows])\n",
        "the hard course's call alone: right there, but the tilt's expert needs the states",
        test_dagger_label=2, test_dagger_tilt=0),
    _p3("labels_from_the_expert_path", "dagger_iteration", FLY,
        FLY.replace("collect_visited(policy, expert,", "collect_visited(expert, expert,"),
        "flies the expert, not the learner: labels on the expert's own path, BC with more demonstrations; "
        "enough on the hard course, not with the tilt", test_dagger_iteration=0, test_dagger_tilt=0),
    _p3("plain_bc", "dagger_iteration", ITERATION, "    return states, actions\n",
        "never asks the expert: every learner is BC on the start",
        test_dagger_iteration=0, test_dagger_hard=0, test_dagger_tilt=0),
    _p3("beta_one_iteration_late", "dagger_iteration", BETA,
        "    beta = config.beta0 * config.beta_decay ** (iteration + 1)\n", "counts iterations from 1",
        test_dagger_iteration=0),
]

CORRECT_VARIANTS = [
    _p2("broadcast_with_none", "fm_schedule", "        t = t.reshape(-1, 1)\n", "        t = t[:, None]\n"),
    _p2("torch_lerp", "fm_schedule", LERP, "        x_t = torch.lerp(noise, x1, t)\n"),
    _p2("noise_plus_t_times_difference", "fm_schedule", LERP, "        x_t = noise + t * (x1 - noise)\n"),
    _p2("transposed_start_noise", "fm_schedule", START,
        "        x = torch.randn(self.action_dim, batch, device=state.device).T\n"),
    _p2("explicit_mean", "fm_loss", LOSS, "    return ((policy.model(x_t, states, t) - velocity) ** 2).mean()\n"),
    _p2("interpolate_row_loop", "fm_schedule", LERP + "        return x_t, x1 - noise\n",
        "        rows = [t[i] * x1[i] + (1.0 - t[i]) * noise[i] for i in range(x1.shape[0])]\n"
        "        return torch.stack(rows), x1 - noise\n"),
    _p2("sample_with_linspace", "fm_schedule", LOOP + TAU,
        "        for i, time in enumerate(torch.linspace(0, 1, self.num_steps + 1)[:-1].tolist()):\n"
        "            tau = torch.full((batch,), time, device=state.device)\n"),
    _p1("bc_explicit_mean", "bc_loss", "F.mse_loss(policy(states), actions)", "((policy(states) - actions) ** 2).mean()"),
    _p3("labels_row_by_row", "dagger_label", LABEL_BODY,
        "    rows = [expert.plan_at(visited.layout(k), [x], s[None])[0]\n"
        "            for k, x, s in zip(visited.layout_keys, visited.bird_x, visited.states)]\n"
        "    return np.array(rows, dtype=np.float32).reshape(-1, ACTION_CHUNK)\n"),
    _p3("aggregate_with_vstack", "dagger_aggregate", AGGREGATE,
        "    return np.vstack((states, new_states)), np.vstack((actions, new_actions))\n"),
]

ALL = {s.name: s for s in BUGS + CORRECT_VARIANTS}
