"""The grader's own pieces of Problem 3: the expert's labels to compare with, and the learner it trains.

Problem 3's end-to-end grade is for the student's DAgger (labels, aggregation, the
iteration), not for their Problem 1, so the learner is the grader's: built, trained and
flown in the trusted process; the student's code only ever calls it.
"""

import numpy as np
import torch
from torch import nn


def reference_labels(expert, visited) -> np.ndarray:
    """The chunks ``expert`` plans at every row of ``visited``, (N, 20) float32, one course at a time."""
    out = np.empty((len(visited), 20), dtype=np.float32)
    for course in np.unique(visited.layout_keys):
        where = np.flatnonzero(visited.layout_keys == course)
        out[where] = expert.plan_at(visited.layout(course), visited.bird_x[where], visited.states[where])
    return out


class GradersLearner(nn.Module):
    """(B, 4) states (``state_dim`` of them: 6 in the tilt setting) -> (B, 20) chunks in (0, 1); called from the
    student's rollouts with numpy or tensors."""

    def __init__(self, width: int = 256, rollout_batch: int = 0, state_dim: int = 4):
        super().__init__()
        self.first = nn.Linear(state_dim, width)
        self.second = nn.Linear(width, width)
        self.out = nn.Linear(width, 20)
        self.rollout_batch = rollout_batch  # episodes the student's code may fly side by side (autograder.grading.worker_client)

    def forward(self, batch):
        with torch.set_grad_enabled(self.training):
            x = torch.as_tensor(batch, dtype=torch.float32)
            return torch.sigmoid(self.out(torch.relu(self.second(torch.relu(self.first(x))))))


def squared_error(policy, states, actions):
    return ((policy(states) - actions) ** 2).mean()
