"""Twin critics evaluated as one batched network.

TD3 and SAC keep two Q-networks with CleanRL's layout ((obs, action) -> 256 -> 256 -> 1). Run
one after the other they cost two sets of small matrix products and twice the per-operation
overhead of eager PyTorch; stacked here, each layer of both is one batched product
(``baddbmm``), with exactly the arithmetic of the separate networks. Model files keep the
separate layout (``qf1``/``qf2`` state dicts of ``nn.Linear`` layers), so teachers, exports
and other tools read them unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn as nn

LAYERS = ("fc1", "fc2", "fc3")


class CriticEnsemble(nn.Module):
    """``n`` MLP critics stacked: the weights of layer ``fc*`` are one (n, in, out) tensor.

    >>> import torch.nn as nn
    >>> def critic(): return nn.ModuleDict({"fc1": nn.Linear(4, 8), "fc2": nn.Linear(8, 8), "fc3": nn.Linear(8, 1)})
    >>> ensemble = CriticEnsemble([critic(), critic()])
    >>> ensemble(torch.zeros(5, 3), torch.zeros(5, 1)).shape
    torch.Size([2, 5])
    """

    def __init__(self, critics: Sequence[nn.Module]) -> None:
        super().__init__()
        self.size = len(critics)
        for layer in LAYERS:
            linears = [
                getattr(critic, layer) if hasattr(critic, layer) else critic[layer]
                for critic in critics
            ]
            weight = torch.stack([linear.weight.detach().T for linear in linears]).contiguous()
            bias = torch.stack([linear.bias.detach()[None] for linear in linears]).contiguous()
            self.register_parameter(f"{layer}_weight", nn.Parameter(weight))  # (n, in, out)
            self.register_parameter(f"{layer}_bias", nn.Parameter(bias))  # (n, 1, out)

    def forward(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        members: int | None = None,
        frozen: bool = False,
    ) -> torch.Tensor:
        """Q-values, shape (n, batch); ``members=k``: only the first k critics.

        ``frozen``: no gradient reaches the critics' weights, only the inputs (the actor's
        loss needs dQ/da, never dQ/dθ: this skips the weight gradients it would throw away).
        """
        k = self.size if members is None else members
        x = torch.cat([obs, action], 1).expand(k, -1, -1)
        for i, layer in enumerate(LAYERS):
            weight, bias = getattr(self, f"{layer}_weight"), getattr(self, f"{layer}_bias")
            if k < self.size:  # (slicing all of them would cost a gradient copy for nothing)
                weight, bias = weight[:k], bias[:k]
            if frozen:
                weight, bias = weight.detach(), bias.detach()
            x = torch.baddbmm(bias, x, weight)
            if i < len(LAYERS) - 1:
                x = torch.relu_(
                    x
                )  # in place: baddbmm needs its inputs for backward, not its output
        return x.squeeze(-1)

    def member_state_dict(self, i: int) -> dict[str, torch.Tensor]:
        """Critic ``i`` as the state dict of its ``nn.Linear`` layers (fc1.weight is (out, in))."""
        return member_state_dict(self.state_dict(), i)

    def load_member_state_dict(self, i: int, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for layer in LAYERS:
                weight, bias = getattr(self, f"{layer}_weight"), getattr(self, f"{layer}_bias")
                if state[f"{layer}.weight"].T.shape != weight[i].shape:
                    raise RuntimeError(
                        f"{layer}.weight: shape {tuple(state[f'{layer}.weight'].shape)} does not fit"
                    )
                weight[i].copy_(state[f"{layer}.weight"].T)
                bias[i, 0].copy_(state[f"{layer}.bias"])


def member_state_dict(ensemble_state: dict[str, torch.Tensor], i: int) -> dict[str, torch.Tensor]:
    """Critic ``i`` of a ``CriticEnsemble.state_dict()`` (from a checkpoint, say), in ``nn.Linear`` layout."""
    state = {}
    for layer in LAYERS:
        state[f"{layer}.weight"] = ensemble_state[f"{layer}_weight"][i].detach().T.clone()
        state[f"{layer}.bias"] = ensemble_state[f"{layer}_bias"][i, 0].detach().clone()
    return state


def critic_stats(stats: dict[str, torch.Tensor], qf_a: torch.Tensor, losses: torch.Tensor) -> None:
    """CleanRL's critic tags: each critic's mean value and loss, and their mean loss."""
    values, losses = qf_a.detach().mean(1), losses.detach()
    stats.update(qf1_values=values[0], qf2_values=values[1], qf1_loss=losses[0], qf2_loss=losses[1],
                 qf_loss=losses.sum() / 2.0)  # fmt: skip
