"""The velocity network: a small 1D temporal U-Net (after Chi et al.'s Diffusion Policy).

The 20 target heights of a chunk form a 1-channel signal over 20 time steps. The
U-Net convolves along that axis, halves it twice (20 -> 10 -> 5) and comes back up
with skip connections, and every residual block is told the flow time ``tau`` and
the state through FiLM (a per-channel scale and shift). Two choices are made for
speed on a CPU and change no maths: signals are held channels-last (see
``TemporalConv``) and all FiLM parameters come from one Linear layer.

``TemporalNoisePredictor(x (B, 20), state (B, 4), t (B,)) -> (B, 20)`` wraps it
with the shapes the course uses and, given the chunks' mean and spread, preconditions it
(Karras et al., 2022): the velocity that would be exact for Gaussian chunks of that mean
and spread is computed in closed form, and the U-Net learns the rest at unit scale. Students
are given this file; they do not edit it.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    """Sinusoidal features of a float time ``(B,) -> (B, dim)``.

    Diffusion Policy's version was made for integer steps 0..99; flow time lives in
    [0, 1], so it is scaled by ``scale`` first or the features would barely move.
    """

    def __init__(self, dim: int, scale: float = 100.0):
        super().__init__()
        half = dim // 2
        self.scale = scale
        self.register_buffer("freqs", torch.exp(-math.log(10000.0) * torch.arange(half) / (half - 1)), persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        angles = (self.scale * t)[:, None] * self.freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


ACTIVATIONS = {"mish": nn.Mish, "silu": nn.SiLU}

# Inside the U-Net a 1D signal (B, C, T) is held as (B, C, 1, T) in channels-last memory.
# Why: on the CPU, oneDNN runs channels-last 2D convolutions without reordering the
# activations before and after every call; at these sizes that saved a sixth to a fifth
# of the network's time. The maths is the 1D convolution's.
CHANNELS_LAST = torch.channels_last


def to_signal_2d(x: torch.Tensor) -> torch.Tensor:
    """``(B, C, T) -> (B, C, 1, T)`` in channels-last memory."""
    return x.unsqueeze(2).contiguous(memory_format=CHANNELS_LAST)


class TemporalConv(nn.Conv2d):
    """Conv1d along time on ``(B, C_in, 1, T) -> (B, C_out, 1, T')`` channels-last signals."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1, padding: int = 0):
        super().__init__(in_channels, out_channels, (1, kernel_size), stride=(1, stride), padding=(0, padding))
        self.to(memory_format=CHANNELS_LAST)


class TemporalConvTranspose(nn.ConvTranspose2d):
    """ConvTranspose1d along time on channels-last ``(B, C_in, 1, T) -> (B, C_out, 1, T')`` signals."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1, padding: int = 0):
        super().__init__(in_channels, out_channels, (1, kernel_size), stride=(1, stride), padding=(0, padding))
        self.to(memory_format=CHANNELS_LAST)


class PointwiseConv(nn.Linear):
    """A kernel-1 convolution ``(B, C_in, 1, T) -> (B, C_out, 1, T)``, computed as a matrix product.

    In channels-last memory the channels are the innermost axis, so this is a plain
    ``Linear`` on a view: several times cheaper than a convolution call at these sizes.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class Conv1dBlock(nn.Module):
    """Conv -> GroupNorm -> activation, length preserved: ``(B, C_in, 1, T) -> (B, C_out, 1, T)``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8, activation="mish"):
        super().__init__()
        self.block = nn.Sequential(
            TemporalConv(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            ACTIVATIONS[activation](),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks with FiLM between them, plus a residual path.

    ``forward(x (B, C_in, 1, T), film (B, 2 * C_out))``: ``film`` holds this block's
    per-channel scale and shift, computed from the condition by the U-Net.
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int = 5, n_groups: int = 8, activation: str = "mish",
    ):
        super().__init__()
        self.first = Conv1dBlock(in_channels, out_channels, kernel_size, n_groups, activation)
        self.second = Conv1dBlock(out_channels, out_channels, kernel_size, n_groups, activation)
        self.residual = PointwiseConv(in_channels, out_channels) if in_channels != out_channels else nn.Identity()
        self.film_size = 2 * out_channels

    def forward(self, x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        scale, shift = film[:, :, None, None].chunk(2, dim=1)
        h = self.second(scale * self.first(x) + shift)
        return h + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """U-Net over the time axis: ``(B, input_dim, T), tau (B,), global_cond (B, G) -> (B, input_dim, T)``.

    With three ``down_dims`` the horizon ``T`` must be divisible by 4.
    """

    def __init__(
        self,
        input_dim: int = 1,
        global_cond_dim: int = 4,
        time_embed_dim: int = 64,
        down_dims: tuple[int, ...] = (32, 64, 128),
        kernel_size: int = 5,
        n_groups: int = 8,
        activation: str = "mish",
        blocks_per_stage: int = 2,
    ):
        super().__init__()
        if blocks_per_stage not in (1, 2):
            raise ValueError(f"blocks_per_stage must be 1 or 2, got {blocks_per_stage}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}: use one of {sorted(ACTIVATIONS)}")
        self.time_encoder = nn.Sequential(
            SinusoidalPosEmb(time_embed_dim),
            nn.Linear(time_embed_dim, 4 * time_embed_dim),
            ACTIVATIONS[activation](),
            nn.Linear(4 * time_embed_dim, time_embed_dim),
        )
        dims = [input_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:]))
        block = lambda i, o: ConditionalResidualBlock1D(i, o, kernel_size, n_groups, activation)  # noqa: E731

        self.down = nn.ModuleList()
        for index, (c_in, c_out) in enumerate(pairs):
            last = index == len(pairs) - 1
            self.down.append(nn.ModuleList([
                block(c_in, c_out),
                block(c_out, c_out) if blocks_per_stage == 2 else nn.Identity(),
                nn.Identity() if last else TemporalConv(c_out, c_out, 3, stride=2, padding=1),
            ]))
        self.mid = nn.ModuleList([block(down_dims[-1], down_dims[-1]) for _ in range(blocks_per_stage)])
        self.up = nn.ModuleList()
        # Every up stage doubles the length back; the finest skip is not reused, as in Diffusion Policy.
        for c_in, c_out in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([
                block(2 * c_out, c_in),
                block(c_in, c_in) if blocks_per_stage == 2 else nn.Identity(),
                TemporalConvTranspose(c_in, c_in, 4, stride=2, padding=1),
            ]))
        self.final = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups, activation),
            PointwiseConv(down_dims[0], input_dim),
        )
        # Diffusion Policy gives every block its own Linear from the condition to its FiLM
        # parameters; one Linear with all of them stacked is the same function in one call.
        self._blocks = [m for m in self.modules() if isinstance(m, ConditionalResidualBlock1D)]
        self._film_sizes = [b.film_size for b in self._blocks]
        self.film = nn.Sequential(
            ACTIVATIONS[activation](), nn.Linear(time_embed_dim + global_cond_dim, sum(self._film_sizes)),
        )

    def forward(self, x: torch.Tensor, tau: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        cond = torch.cat([self.time_encoder(tau), global_cond], dim=-1)
        films = dict(zip(map(id, self._blocks), self.film(cond).split(self._film_sizes, dim=1)))

        def apply(block: nn.Module, h: torch.Tensor) -> torch.Tensor:
            return h if isinstance(block, nn.Identity) else block(h, films[id(block)])

        x = to_signal_2d(x)
        skips = []
        for first, second, downsample in self.down:
            x = apply(second, apply(first, x))
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = apply(block, x)
        for first, second, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(apply(second, apply(first, x)))
        return self.final(x).squeeze(2)


class TemporalNoisePredictor(nn.Module):
    """Velocity network ``model(x (B, 20), state (B, 4), t (B,)) -> (B, 20)``.

    ``t`` may also be a number or a ``(B, 1)`` tensor; it is broadcast to ``(B,)``.
    States in [0, 1] are mapped to [-1, 1] before conditioning.
    """

    def __init__(
        self,
        action_dim: int = 20,
        state_dim: int = 4,
        down_dims=(32, 64, 128),
        time_embed_dim: int = 64,
        activation: str = "silu",
        kernel_size: int = 5,
        blocks_per_stage: int = 2,
        state_embed_dim: int = 64,
        chunk_mean: float | None = None,
        chunk_std: float | None = None,
    ):
        super().__init__()
        if (chunk_mean is None) != (chunk_std is None) or (chunk_std is not None and not chunk_std > 0):
            raise ValueError(f"chunk_mean and chunk_std go together, chunk_std > 0; got {chunk_mean}, {chunk_std}")
        self.action_dim = action_dim
        self.state_dim = state_dim
        self.chunk_mean, self.chunk_std = chunk_mean, chunk_std
        # A small MLP turns the 4 numbers into features the FiLM layers can use sharply
        # (which gap is nearer matters more than any single coordinate).
        self.state_encoder = nn.Sequential(
            nn.Linear(state_dim, state_embed_dim), ACTIVATIONS[activation](), nn.Linear(state_embed_dim, state_embed_dim)
        )
        self.unet = ConditionalUnet1D(
            input_dim=1,
            global_cond_dim=state_embed_dim,
            time_embed_dim=time_embed_dim,
            down_dims=tuple(down_dims),
            activation=activation,
            kernel_size=kernel_size,
            blocks_per_stage=blocks_per_stage,
        )

    def forward(self, x: torch.Tensor, state: torch.Tensor, t) -> torch.Tensor:
        if x.ndim != 2 or x.shape[1] != self.action_dim:
            raise ValueError(f"x must have shape (B, {self.action_dim}), got {tuple(x.shape)}")
        if state.shape != (x.shape[0], self.state_dim):
            raise ValueError(f"state must have shape ({x.shape[0]}, {self.state_dim}), got {tuple(state.shape)}")
        t = torch.as_tensor(t, dtype=x.dtype, device=x.device).reshape(-1)
        if t.numel() == 1:
            t = t.expand(x.shape[0])
        if t.shape != (x.shape[0],):
            raise ValueError(f"t must have shape ({x.shape[0]},), got {tuple(t.shape)}")
        state = self.state_encoder(state.to(x.dtype) * 2.0 - 1.0)
        if self.chunk_std is None:
            return self.unet(x.unsqueeze(1), t, state).squeeze(1)
        return self._preconditioned(x, t, state)

    def _preconditioned(self, x: torch.Tensor, t: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        # Karras et al.'s (2022) preconditioning, for the straight flow x_t = t x1 + (1 - t) noise:
        # the linear part of the best velocity for chunks of mean m and spread s is computed here and the
        # U-Net learns what is left, scaled to unit variance. The chunks' spread (about 0.14) is a
        # seventh of the noise's, so without it that part is a fiftieth of the loss, learnt last.
        m, s = self.chunk_mean, self.chunk_std
        tt = t[:, None]
        var = (tt * s) ** 2 + (1 - tt) ** 2
        spread = var.sqrt()
        centred = x - tt * m
        skip = (tt * s * s - (1 - tt)) / var
        learnt = self.unet((centred / spread).unsqueeze(1), t, state).squeeze(1)
        return m + skip * centred + (s / spread) * learnt
