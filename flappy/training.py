"""One training loop for every policy: Adam, seeded minibatches, warm-up + cosine LR, EMA.

``train(policy, loss_fn, states, actions, TrainConfig(...))`` calls
``loss_fn(policy, states_batch (B, 4), actions_batch (B, 20)) -> scalar tensor`` on
minibatches drawn with a generator seeded by ``config.seed``; torch's global RNG
(which the loss uses for noise and times) is seeded too, inside a fork, so the same
seed gives the same weights and the caller's RNG is left as it was. With
``choice_weight`` above 1 the minibatches favour the pairs where the bird must pick a
gap (``flappy.demos.choice_pairs``); at 1 they are drawn uniformly, as always.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch


@dataclass
class TrainConfig:
    """How to train. ``ema_decay=None`` turns the weight average off."""

    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    warmup_steps: int = 100
    final_lr_fraction: float = 0.1  # the cosine decay ends at lr * this
    ema_decay: float | None = None
    grad_clip: float | None = 1.0
    # Pairs approaching a double pipe (flappy.demos.choice_pairs) are drawn this many times as often.
    choice_weight: int = 1
    seed: int = 0

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError(f"steps must be at least 1, got {self.steps}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if not 0 <= self.warmup_steps <= self.steps:
            raise ValueError(f"warmup_steps must lie in [0, steps={self.steps}], got {self.warmup_steps}")
        if not 0 <= self.final_lr_fraction <= 1:
            raise ValueError(f"final_lr_fraction must lie in [0, 1], got {self.final_lr_fraction}")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            raise ValueError(f"ema_decay must lie in (0, 1) or be None, got {self.ema_decay}")
        if not (isinstance(self.choice_weight, int) and self.choice_weight >= 1):
            raise ValueError(f"choice_weight must be a whole number >= 1, got {self.choice_weight!r}")

    def lr_at(self, step: int) -> float:
        """Learning rate of optimiser step ``step`` (0-based)."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        progress = (step - self.warmup_steps) / max(self.steps - self.warmup_steps, 1)
        cosine = 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
        return self.lr * (self.final_lr_fraction + (1 - self.final_lr_fraction) * cosine)


@dataclass
class TrainResult:
    """Loss of every step ``(steps,)`` and the wall time of training."""

    losses: list = field(default_factory=list)
    seconds: float = 0.0

    def smoothed(self, window: int = 50) -> list:
        """Running mean of the losses over ``window`` steps, for plotting."""
        out, total = [], 0.0
        for i, value in enumerate(self.losses):
            total += value
            if i >= window:
                total -= self.losses[i - window]
            out.append(total / min(i + 1, window))
        return out


def train(policy: torch.nn.Module, loss_fn, states, actions, config: TrainConfig | None = None,
          progress: bool = True, desc: str = "training") -> TrainResult:
    """Train ``policy`` in place on ``states (N, 4)`` and ``actions (N, 20)``; see the module docstring.

    With EMA on, the policy ends with the averaged weights. ``desc`` names the work on the progress bar.
    """
    from flappy.progress import progress_bar

    config = config or TrainConfig()
    states = torch.as_tensor(states, dtype=torch.float32)
    actions = torch.as_tensor(actions, dtype=torch.float32)
    if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions):
        raise ValueError(f"states (N, 4) and actions (N, 20) must pair up, got {tuple(states.shape)} and "
                         f"{tuple(actions.shape)}")
    parameters = [p for p in policy.parameters() if p.requires_grad]
    if not parameters:
        raise ValueError("the policy has no trainable parameters: does its network live in an nn.Module attribute?")
    device = parameters[0].device
    states, actions = states.to(device), actions.to(device)
    # foreach: one call per step for all the weights, not one per tensor; the same numbers, about 6 % less time.
    optimizer = torch.optim.Adam(parameters, lr=config.lr, foreach=True)
    ema = _EMA(policy, config.ema_decay) if config.ema_decay else None
    batches = torch.Generator().manual_seed(config.seed)
    pool = _drawn_from(states, config.choice_weight)
    result = TrainResult()
    start = time.perf_counter()
    policy.train()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        with progress_bar(config.steps, desc, enabled=progress) as bar:
            for step in range(config.steps):
                for group in optimizer.param_groups:
                    group["lr"] = config.lr_at(step)
                index = pool[torch.randint(len(pool), (config.batch_size,), generator=batches)].to(device)
                loss = loss_fn(policy, states[index], actions[index])
                _check_loss(loss)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if config.grad_clip:
                    torch.nn.utils.clip_grad_norm_(parameters, config.grad_clip, foreach=True)
                optimizer.step()
                if ema:
                    ema.update(policy)
                result.losses.append(float(loss.detach()))
                bar.update(1)
                if step % 50 == 0:
                    bar.set_postfix(loss=f"{result.losses[-1]:.3g}", refresh=False)
    if ema:
        ema.copy_to(policy)
    policy.eval()
    result.seconds = time.perf_counter() - start
    return result


def _drawn_from(states: torch.Tensor, choice_weight: int) -> torch.Tensor:
    """The indices minibatches are drawn from, ``(M,)``: every pair once, then the choice pairs
    ``choice_weight - 1`` more times. At weight 1 that is ``arange(N)``, so the draws are those of before."""
    every = torch.arange(len(states))
    if choice_weight == 1:
        return every
    from flappy.demos import choice_pairs

    chosen = torch.from_numpy(choice_pairs(states.cpu().numpy())).nonzero().flatten()
    return torch.cat([every, chosen.repeat(choice_weight - 1)])


def _check_loss(loss) -> None:
    if not isinstance(loss, torch.Tensor) or loss.ndim != 0:
        shape = tuple(loss.shape) if isinstance(loss, torch.Tensor) else type(loss).__name__
        raise ValueError(f"the loss function must return a scalar tensor, got {shape}: average it, e.g. .mean()")
    if not loss.requires_grad:
        raise ValueError("the loss does not depend on the policy's parameters (no gradient): "
                         "compute it from the policy's output")
    value = float(loss.detach())
    if not math.isfinite(value):
        raise FloatingPointError(f"the loss became {value}: check the loss function for a division or log")


class _EMA:
    """Exponential moving average of a module's floating-point parameters."""

    def __init__(self, module: torch.nn.Module, decay: float):
        self.decay = decay
        self.shadow = [p.detach().clone() for p in module.parameters()]

    @torch.no_grad()
    def update(self, module: torch.nn.Module) -> None:
        torch._foreach_lerp_(self.shadow, [p.detach() for p in module.parameters()], 1.0 - self.decay)

    @torch.no_grad()
    def copy_to(self, module: torch.nn.Module) -> None:
        for shadow, p in zip(self.shadow, module.parameters()):
            p.copy_(shadow)
