"""The replay buffer of the off-policy algorithms (TD3, SAC), and samples of it kept in a file.

A sample file (``NAME.buffer.npz``, written by ``snapshotrl teacher export --buffer N``) holds
transitions drawn uniformly from a run's replay buffer. A run that goes on from the run's model
with ``init_from`` can start its buffer with them (``init_buffer``): without old transitions
TD3 and SAC often fall far below a trained model in their first few thousand updates
(docs/experiments.md, "Training a teacher in parts", says how often and what the sample did).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

SAMPLE_SUFFIX = ".buffer.npz"
FLOAT16_MAX = float(np.finfo(np.float16).max)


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

    def extend(self, arrays: dict[str, np.ndarray]) -> None:
        """Add transitions (``FIELDS`` arrays, oldest first), as that many :meth:`add` calls."""
        for i in range(len(arrays["rewards"])):
            self.add(*(arrays[name][i] for name in self.FIELDS))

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


def write_sample(
    state: dict[str, Any],
    path: str | os.PathLike,
    transitions: int,
    env_id: str,
    seed: int = 0,
) -> int:
    """Write ``transitions`` transitions drawn without replacement from a buffer's
    :meth:`ReplayBuffer.state_dict` (all of them if it holds fewer) to ``path``, an ``.npz``
    that needs no pickle to read. Each field is float16 when all its values fit one (half the
    size; a training aid, not a record), float32 otherwise. Returns how many it wrote."""
    size = int(state["size"])
    if size == 0:
        raise ValueError("the replay buffer is empty: nothing to sample")
    count = min(int(transitions), size)
    index = np.sort(np.random.default_rng(seed).choice(size, count, replace=False))
    arrays: dict[str, np.ndarray] = {"env_id": np.array(env_id)}
    for name in ReplayBuffer.FIELDS:
        values = np.asarray(state[name][:size])[index]
        fits = np.abs(values).max(initial=0.0) <= FLOAT16_MAX
        arrays[name] = values.astype(np.float16 if fits else np.float32)
    tmp = f"{os.fspath(path)}.tmp.npz"  # np.savez adds .npz to a name without it
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return count


def read_sample(path: str | os.PathLike, env_id: str, obs_dim: int, act_dim: int) -> dict:
    """The transitions of a sample file, as float32 arrays, checked against the run's env and
    shapes; a one-line ``ValueError`` for a file that is not one."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in ("env_id", *ReplayBuffer.FIELDS)}
    except FileNotFoundError:
        raise FileNotFoundError(f"init_buffer: no file at {path}") from None
    except Exception as error:  # not a zip, a field missing, an object array
        raise ValueError(
            f"init_buffer: {path} is not a replay-buffer sample ({type(error).__name__}: "
            f"{error}); write one with `snapshotrl teacher export RUN --buffer N`"
        ) from None
    found = arrays.pop("env_id")
    found = str(found) if found.ndim == 0 else repr(found.tolist())
    if found != env_id:
        raise ValueError(f"init_buffer: {path} holds transitions of {found}, not of {env_id}")
    rewards = arrays["rewards"]
    if rewards.ndim != 1 or rewards.shape[0] == 0:
        raise ValueError(f"init_buffer: {path} holds no transitions (rewards {rewards.shape})")
    count = rewards.shape[0]
    shapes = {
        "obs": (count, obs_dim),
        "actions": (count, act_dim),
        "rewards": (count,),
        "next_obs": (count, obs_dim),
        "terminated": (count,),
    }
    for name, shape in shapes.items():
        if arrays[name].shape != shape or arrays[name].dtype.kind != "f":
            raise ValueError(
                f"init_buffer: {path}'s {name} is {arrays[name].dtype} {arrays[name].shape}, "
                f"not float {shape}"
            )
        if not np.isfinite(arrays[name]).all():
            raise ValueError(f"init_buffer: {path}'s {name} holds values that are not finite")
        arrays[name] = arrays[name].astype(np.float32)
    return arrays
