"""Torch set-up and the small numeric helpers the algorithms share."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import threadpoolctl
import torch

from .config import RunConfig


def set_up_torch(config: Any) -> None:
    """Threads and matrix-product precision for this run (both are process-wide in torch).

    ``threads`` also limits numpy's BLAS: the CPU's PPO update (``ppo_numpy``) multiplies
    matrices in numpy, and a BLAS that starts a thread per core would compete with the other
    runs of a sweep, and give other numbers on a machine with another number of cores."""
    choices = {f.name: f for f in dataclasses.fields(RunConfig)}["matmul_precision"].metadata[
        "choices"
    ]
    if config.matmul_precision not in choices:
        raise ValueError(
            f"matmul_precision must be one of {', '.join(choices)}, not {config.matmul_precision!r}"
        )
    if config.threads:
        torch.set_num_threads(config.threads)
        threadpoolctl.threadpool_limits(config.threads, user_api="blas")  # until the process ends
    torch.set_float32_matmul_precision(config.matmul_precision)


def adam(params, lr: float, **kwargs: Any) -> torch.optim.Adam:
    """Adam, fused into one kernel per step where this torch has that for the parameters' device
    (the same update as the default multi-tensor Adam, to float rounding)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)
    except (RuntimeError, ValueError):  # an older torch, or a device without a fused Adam
        return torch.optim.Adam(params, lr=lr, **kwargs)


def numpy_layer(layer: torch.nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(weight as (in, out), bias): numpy views of a CPU layer's parameters, no copies."""
    return layer.weight.detach().numpy().T, layer.bias.detach().numpy()


def polyak_update(pairs: list[tuple[torch.nn.Module, torch.nn.Module]], tau: float) -> None:
    """target <- (1 - tau) target + tau online for each (online, target) pair, in one multi-tensor call."""
    with torch.no_grad():
        targets = [p for _, target in pairs for p in target.parameters()]
        online = [p for net, _ in pairs for p in net.parameters()]
        torch._foreach_lerp_(targets, online, tau)  # what torch's own optimizers use for this
