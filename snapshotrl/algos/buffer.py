"""The replay buffer of the off-policy algorithms (TD3, SAC)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


class ReplayBuffer:
    """Transitions in preallocated float32 arrays; batches are drawn on the torch side.

    The numpy arrays and the torch tensors share memory, so adding a transition is a few
    numpy writes and sampling is one ``randint`` and one ``index_select`` per field.
    """

    FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, device: str = "cpu") -> None:
        self.capacity, self.device = int(capacity), torch.device(device)
        shapes = {
            "obs": (obs_dim,),
            "actions": (act_dim,),
            "rewards": (),
            "next_obs": (obs_dim,),
            "terminated": (),
        }
        self.arrays = {
            name: np.zeros((self.capacity, *shapes[name]), dtype=np.float32) for name in self.FIELDS
        }
        self.tensors = {name: torch.from_numpy(array) for name, array in self.arrays.items()}
        self.size = self.position = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.position
        a = self.arrays
        a["obs"][i], a["actions"][i], a["rewards"][i] = obs, action, reward
        a["next_obs"][i], a["terminated"][i] = next_obs, terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        index = torch.randint(self.size, (batch_size,), generator=generator)
        return {
            name: t.index_select(0, index).to(self.device, non_blocking=True)
            for name, t in self.tensors.items()
        }

    def state_dict(self) -> dict[str, Any]:
        """The stored transitions, oldest first (so a buffer of another capacity can take them)."""
        order = np.arange(self.size)
        if self.size == self.capacity:
            order = np.roll(order, -self.position)
        index = torch.from_numpy(order)
        return {
            "size": self.size,
            "position": self.position,
            "capacity": self.capacity,
            **{name: self.tensors[name].index_select(0, index) for name in self.FIELDS},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        size = int(state["size"])
        if int(state["capacity"]) == self.capacity and size == self.capacity:
            # Same full buffer: put every transition back in its slot, so that sampling after a
            # resume draws exactly what it would have drawn.
            shift, kept = int(state["position"]), size
        else:  # another capacity: oldest first, a smaller buffer keeping the newest
            shift, kept = 0, min(size, self.capacity)
        for name in self.FIELDS:
            chronological = state[name][size - kept :].numpy()
            self.arrays[name][:kept] = np.roll(chronological, shift, axis=0)
        self.size, self.position = kept, shift or kept % self.capacity
