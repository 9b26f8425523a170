"""Speed of the environment, of batched evaluation and of one velocity-network call.

    python -m benchmarks.bench_env [--repeats 5]

Writes its figures (medians of ``--repeats`` runs) into the "Environment" section of
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from benchmarks.results import machine_line, median_row, write_section
from flappy import Expert, FlappyEnv, evaluate


def env_steps_per_second(steps: int = 20000) -> float:
    env = FlappyEnv("hard")
    env.reset(seed=0)
    expert = Expert(0)
    plan = expert.plan(env)
    start = time.perf_counter()
    for i in range(steps):
        if i % 10 == 0:
            plan = expert.plan(env)
        _, _, terminated, truncated, _ = env.step(plan[i % 10])
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


class DummyTorchPolicy(torch.nn.Module):
    """A small MLP shaped like the BC policy, steered to the upper gap so episodes run long."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(4, 256), torch.nn.ReLU(), torch.nn.Linear(256, 20))

    def forward(self, states):
        return (states[:, 1:2] + 0.0 * self.net(states)).expand(-1, 20)


def network_call_ms(batch: int, train: bool, calls: int) -> float:
    """Mean milliseconds of one velocity-net call (``train``: forward, backward and Adam step)."""
    from flappy.policies import make_velocity_net

    torch.manual_seed(0)
    net = make_velocity_net().train(train)
    x, states, t = torch.rand(batch, 20), torch.rand(batch, 4), torch.rand(batch)
    optimiser = torch.optim.Adam(net.parameters())

    def call():
        if not train:
            with torch.no_grad():
                return net(x, states, t)
        loss = (net(x, states, t) - x).pow(2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    for _ in range(5):
        call()
    return 1000 * timed(lambda: [call() for _ in range(calls)]) / calls


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rates = [env_steps_per_second() for _ in range(args.repeats)]
    expert_times = [timed(lambda: evaluate(Expert(0), "hard", 50, progress=False)) for _ in range(args.repeats)]
    dummy = DummyTorchPolicy()
    dummy_times = [timed(lambda: evaluate(dummy, "hard", 50, progress=False)) for _ in range(args.repeats)]
    forward_ms = [network_call_ms(50, False, 200) for _ in range(args.repeats)]
    step_ms = [network_call_ms(256, True, 20) for _ in range(args.repeats)]
    rows = [
        "| measure | median | runs |",
        "|---|---|---|",
        median_row("one env, steps per second (expert re-planning every 10 steps)", rates, "{:,.0f}"),
        median_row("`evaluate`, 50 hard episodes, expert (target ≤ 2 s)", expert_times, "{:.2f}", " s"),
        median_row("`evaluate`, 50 hard episodes, dummy torch MLP", dummy_times, "{:.2f}", " s"),
        median_row("velocity network, one call at batch 50 (one Euler step of `evaluate`)", forward_ms, "{:.2f}", " ms"),
        median_row("velocity network, one training step at batch 256", step_ms, "{:.1f}", " ms"),
    ]
    body = "\n".join([machine_line(), "", "Command: `make bench` (`python -m benchmarks.bench_env`).", "", *rows])
    write_section("Environment", body)
    print(body)


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
