"""Stable-Baselines3 ``.zip`` models, read without unpickling anything.

An SB3 zip holds a JSON file (``data``) whose non-JSON values (spaces, the policy class,
schedules) are cloudpickled, and the policy's weights (``policy.pth``) saved with
``torch.save``. Loading it with SB3's own ``load`` unpickles the former, which runs whatever
code the file carries. This module reads only what needs no unpickling: the weights with
``torch.load(weights_only=True)``, the layer sizes from their shapes, the algorithm from the
names of the weights (and the policy class's module, a plain string), the activation from the
plain text SB3 writes beside a pickled ``policy_kwargs``, and the spaces from the env. It
understands SB3's default ``MlpPolicy`` of TD3, SAC and PPO on Box spaces (any ``net_arch``,
any of torch's usual activations); anything else is refused with a one-line error, and can
be loaded with SB3's own loader by those who trust the file (``trust_pickle``).
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

ACTIVATIONS = {
    "ReLU": torch.relu,
    "Tanh": torch.tanh,
    "ELU": torch.nn.functional.elu,
    "LeakyReLU": torch.nn.functional.leaky_relu,
    "GELU": torch.nn.functional.gelu,
    "SiLU": torch.nn.functional.silu,
}
DEFAULT_ACTIVATION = {"td3": "ReLU", "sac": "ReLU", "ppo": "Tanh"}  # SB3's MlpPolicy defaults
# policy_kwargs that do not change what the weights compute (the layer sizes come from the weights)
HARMLESS_KWARGS = {
    "net_arch",
    "n_critics",
    "log_std_init",
    "optimizer_class",
    "optimizer_kwargs",
    "share_features_extractor",
    "ortho_init",
    "normalize_images",
    "activation_fn",
    "use_sde",
    "use_expln",
    "clip_mean",
    "full_std",
    "squash_output",
}
_LAYER = r"\.\d+\.(weight|bias)"
_CRITICS = r"(critic|critic_target)\.qf\d+" + _LAYER
KEYS = {  # every weight name SB3's MlpPolicy of each algorithm has
    "td3": rf"(actor|actor_target)\.mu{_LAYER}|{_CRITICS}",
    "sac": rf"actor\.latent_pi{_LAYER}|actor\.(mu|log_std)\.(weight|bias)|{_CRITICS}",
    "ppo": rf"log_std|mlp_extractor\.(policy_net|value_net){_LAYER}|(action_net|value_net)\.(weight|bias)",
}


class NotUnderstood(ValueError):
    """The zip needs SB3's own (unpickling) loader."""


def read(path: Path) -> tuple[str, dict[str, torch.Tensor], str]:
    """(algorithm, the policy's weights, activation name) of an SB3 zip, unpickling nothing.

    Raises ``ValueError`` for a file that is not a readable SB3 zip and :class:`NotUnderstood`
    for one that is, but needs SB3's loader.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
            weights = archive.read("policy.pth")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as error:
        raise ValueError(
            f"not a readable Stable-Baselines3 model ({type(error).__name__}: {error})"
        ) from None
    try:
        state = torch.load(io.BytesIO(weights), weights_only=True, map_location="cpu")
    except Exception as error:  # a pickle payload, or garbage: never run, refused
        raise ValueError(
            f"its policy.pth holds no plain weights ({type(error).__name__})"
        ) from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError("its policy.pth holds no state dict of tensors")
    algo = _algorithm(state, data)
    unknown = sorted(k for k in state if not re.fullmatch(KEYS[algo], k))
    if unknown:  # a policy of its own shape: what these weights compute is not known here
        raise NotUnderstood(
            f"its {algo} policy has weights SB3's MlpPolicy has not ({', '.join(unknown[:3])})"
        )
    return algo, state, _activation(data.get("policy_kwargs"), algo)


def action_size(algo: str, state: dict[str, torch.Tensor]) -> int:
    """How many action numbers the policy's last layer gives."""
    if algo == "td3":
        return int(_layers(state, "actor.mu")[-1][0].shape[0])
    return int(state["actor.mu.weight" if algo == "sac" else "action_net.weight"].shape[0])


def _algorithm(state: dict[str, torch.Tensor], data: dict[str, Any]) -> str:
    keys = set(state)
    module = (
        str((data.get("policy_class") or {}).get("__module__", ""))
        if isinstance(data, dict)
        else ""
    )
    if "actor.mu.0.weight" in keys and "critic.qf0.0.weight" in keys:
        return "td3"
    if (
        "actor.latent_pi.0.weight" in keys
        and "actor.log_std.weight" in keys
        and "critic.qf0.0.weight" in keys
    ):
        return "sac"
    if (
        "mlp_extractor.policy_net.0.weight" in keys
        and "action_net.weight" in keys
        and "log_std" in keys
    ):
        return "ppo"
    raise NotUnderstood(
        f"its policy ({module or 'unknown class'}) is not SB3's MlpPolicy of TD3, SAC or PPO"
    )


def _activation(kwargs: Any, algo: str) -> str:
    if not kwargs:
        return DEFAULT_ACTIVATION[algo]
    if not isinstance(kwargs, dict):
        raise NotUnderstood("its policy_kwargs cannot be read as text")
    unknown = sorted(k for k in kwargs if not k.startswith(":") and k not in HARMLESS_KWARGS)
    if unknown:
        raise NotUnderstood(f"its policy_kwargs set {', '.join(unknown)}")
    for flag in ("use_sde", "squash_output"):
        if str(kwargs.get(flag, False)) not in ("False", "false"):
            raise NotUnderstood(f"it was trained with {flag}")
    text = str(kwargs.get("activation_fn", ""))
    if not text:
        return DEFAULT_ACTIVATION[algo]
    name = re.sub(r"[^A-Za-z0-9_.]", "", text).split(".")[-1]  # "<class 'torch.nn...ReLU'>" -> ReLU
    if name not in ACTIVATIONS:
        raise NotUnderstood(f"its activation {text!r} is not one of {', '.join(ACTIVATIONS)}")
    return name


def _layers(state: dict[str, torch.Tensor], prefix: str) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """The (weight, bias) pairs of the Sequential under ``prefix``, in order."""
    pattern = re.escape(prefix) + r"\.(\d+)\.weight"
    indices = sorted(int(m.group(1)) for k in state if (m := re.fullmatch(pattern, k)))
    if not indices or any(f"{prefix}.{i}.bias" not in state for i in indices):
        raise NotUnderstood(f"its {prefix} layers are not whole")
    return [(state[f"{prefix}.{i}.weight"], state[f"{prefix}.{i}.bias"]) for i in indices]


def _mlp(
    state: dict[str, torch.Tensor], prefix: str, activation: str
) -> Callable[[torch.Tensor], torch.Tensor]:
    """The Sequential of Linear layers (and activations between them) under ``prefix``."""
    layers = _layers(state, prefix)
    act = ACTIVATIONS[activation]

    def forward(x: torch.Tensor) -> torch.Tensor:
        for n, (w, b) in enumerate(layers):
            x = torch.nn.functional.linear(x, w, b)
            if n < len(layers) - 1:
                x = act(x)
        return x

    return forward


def _linear(state: dict[str, torch.Tensor], name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    w, b = state[f"{name}.weight"], state[f"{name}.bias"]
    return lambda x: torch.nn.functional.linear(x, w, b)


def networks(
    algo: str, state: dict[str, torch.Tensor], activation: str, low: np.ndarray, high: np.ndarray
):
    """(deterministic action in the env's units, value of an observation), both on one
    observation, computed as SB3's ``predict(deterministic=True)`` and critics do."""
    low_t, high_t = (
        torch.as_tensor(low, dtype=torch.float32),
        torch.as_tensor(high, dtype=torch.float32),
    )
    act = ACTIVATIONS[activation]

    def unscale(a: torch.Tensor) -> torch.Tensor:  # SB3's squashed actions live in [-1, 1]
        return low_t + 0.5 * (a + 1.0) * (high_t - low_t)

    def q(name: str) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        critic = _mlp(state, name, activation)
        return lambda x, a: critic(torch.cat([x, a], 1))

    if algo == "td3":
        actor = _mlp(state, "actor.mu", activation)
        squashed = lambda x: torch.tanh(actor(x))
        qf0 = q("critic.qf0")
        return (lambda x: unscale(squashed(x))), (lambda x: qf0(x, squashed(x)))
    if algo == "sac":
        latent, mu = _mlp(state, "actor.latent_pi", activation), _linear(state, "actor.mu")
        n_critics = len({k.split(".")[1] for k in state if k.startswith("critic.qf")})
        critics = [q(f"critic.qf{i}") for i in range(n_critics)]

        def feature(x: torch.Tensor) -> torch.Tensor:
            return act(latent(x))  # latent_pi ends in an activation too

        def value(x: torch.Tensor) -> torch.Tensor:  # at the deterministic action, in [-1, 1]
            a = torch.tanh(mu(feature(x)))
            return torch.stack([critic(x, a) for critic in critics]).min(0).values

        return (lambda x: unscale(torch.tanh(mu(feature(x))))), value
    policy_latent, value_latent = (
        _mlp(state, "mlp_extractor.policy_net", activation),
        _mlp(state, "mlp_extractor.value_net", activation),
    )
    action_net, value_net = _linear(state, "action_net"), _linear(state, "value_net")
    return (lambda x: torch.clamp(action_net(act(policy_latent(x))), low_t, high_t)), (
        lambda x: value_net(act(value_latent(x)))
    )
