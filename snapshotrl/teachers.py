"""Teachers: a deterministic ``policy(obs)`` and a ``value(obs)``, from wherever they were trained.

>>> teacher = load_teacher("builtin", env_id="Hopper-v4")   # doctest: +SKIP
>>> action, value = teacher.policy(obs), teacher.value(obs)  # doctest: +SKIP

Sources ``load_teacher`` understands:

* ``builtin``: a teacher shipped in this package, trained with ``snapshotrl teacher train``
  (their cards say how well): the one of the student's algorithm (``algorithm``) where the env
  has one, else the first shipped of TD3's, SAC's, PPO's; ``builtin:<algorithm>`` picks one
  (:mod:`snapshotrl.builtin`);
* a path to a model written by our trainers (``model.pt``);
* a CleanRL ``.cleanrl_model`` file (TD3: a torch-saved tuple of the actor's, qf1's and qf2's
  state dicts), from a path or from the Hugging Face hub as ``hf://<org>/<repo>`` (e.g.
  ``hf://cleanrl/Hopper-v4-td3_continuous_action-seed1``); always read with
  ``torch.load(weights_only=True)``, so the file cannot run code;
* a Stable-Baselines3 ``.zip`` (TD3, SAC or PPO ``MlpPolicy``), read without unpickling
  (:mod:`snapshotrl.sb3_teacher`): the weights with ``torch.load(weights_only=True)``, the
  spaces from the env. Other zips are refused unless the user opts in to SB3's own loader,
  which unpickles the file (``--trust-pickle``). A model trained inside
  ``VecNormalize`` needs its normalisation statistics, which live in a separate file that is
  not read here: such a teacher would act on unnormalised observations. Export it without
  ``VecNormalize``, or use our PPO, which saves its statistics in the model.

Values (for Status Classification): :data:`VALUES`; a teacher's card says which it has.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from .builtin import BUILTIN_ENVS, builtin_model, builtin_source, builtin_teachers, parse_builtin  # noqa: F401 (part of this module's API)
from .checks import TRUST_PICKLE_VARIABLE
from .checks import trust_pickle as trust_pickle_given
from .errors import SnapshotError
from .runs import RunDir

__all__ = [
    "Teacher",
    "TeacherError",
    "builtin_teachers",
    "evaluate_teacher",
    "export_checkpoint",
    "load_teacher",
    "write_card",
]


# What a teacher's value(obs) is, by the algorithm that trained it (Status Classification
# clusters the dataset's states by it); cards written by write_card say it too.
VALUES = {
    "td3": "Q1(s, pi(s)): the first critic at the policy's action",
    "sac": "min(Q1, Q2)(s, pi(s)): the smaller critic at the policy's deterministic action",
    "ppo": "V(s): the critic, on the observation normalised with the statistics saved with the model",
}


class TeacherError(SnapshotError, ValueError):
    """A teacher file is missing, corrupt, for another env, or of an unknown kind."""


@dataclass
class Teacher:
    """A teacher for one env: ``policy(obs)`` (deterministic) and ``value(obs)``."""

    env_id: str | None
    algorithm: str
    obs_dim: int
    act_dim: int
    policy: Callable[[np.ndarray], np.ndarray]
    value: Callable[[np.ndarray], float]
    source: str
    card: dict[str, Any] = field(default_factory=dict)

    def check_env(self, env: gym.Env) -> None:
        """Refuse an env whose observation or action shape this teacher was not made for."""
        obs_dim = int(np.prod(env.observation_space.shape))
        act_dim = int(np.prod(env.action_space.shape or (1,)))
        if (obs_dim, act_dim) != (self.obs_dim, self.act_dim):
            raise TeacherError(
                f"the teacher {self.source} is for observations of size {self.obs_dim} and actions "
                f"of size {self.act_dim} ({self.env_id or 'env unknown'}); this env has "
                f"{obs_dim} and {act_dim}"
            )


def _mlp_actor(state: dict[str, torch.Tensor]) -> Callable[[torch.Tensor], torch.Tensor]:
    """CleanRL's TD3 actor (fc1, fc2, fc_mu, tanh, action_scale/bias) from a state dict."""
    from .algos.td3 import Actor

    obs_dim, act_dim = state["fc1.weight"].shape[1], state["fc_mu.weight"].shape[0]
    scale, bias = state["action_scale"].numpy(), state["action_bias"].numpy()
    actor = Actor(obs_dim, act_dim, bias - scale, bias + scale)
    actor.load_state_dict(state)
    return actor.eval()


def _td3_teacher(actor_state, qf1_state, env_id, source, card=None) -> Teacher:
    from .algos.td3 import QNetwork

    actor = _mlp_actor(actor_state)
    obs_dim, act_dim = actor.fc1.in_features, actor.fc_mu.out_features
    qf1 = QNetwork(obs_dim, act_dim)
    qf1.load_state_dict(qf1_state)
    qf1.eval()

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return actor(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))[0].numpy()

    @torch.no_grad()
    def value(obs: np.ndarray) -> float:
        x = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        return float(qf1(x, actor(x))[0, 0])

    return Teacher(env_id, "td3", obs_dim, act_dim, policy, value, source, card or {})


def _sac_teacher(actor_state, qf1_state, qf2_state, env_id, source, card=None) -> Teacher:
    from .algos.sac import Actor, SoftQNetwork

    obs_dim, act_dim = actor_state["fc1.weight"].shape[1], actor_state["fc_mean.weight"].shape[0]
    scale, bias = actor_state["action_scale"].numpy(), actor_state["action_bias"].numpy()
    actor = Actor(obs_dim, act_dim, bias - scale, bias + scale)
    actor.load_state_dict(actor_state)
    critics = [SoftQNetwork(obs_dim, act_dim), SoftQNetwork(obs_dim, act_dim)]
    for critic, state in zip(critics, (qf1_state, qf2_state)):
        critic.load_state_dict(state)
        critic.eval()

    def deterministic(x: torch.Tensor) -> torch.Tensor:
        return actor.get_action(x)[2]  # tanh(mean), scaled to the action space

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return deterministic(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))[0].numpy()

    @torch.no_grad()
    def value(obs: np.ndarray) -> float:
        x = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        action = deterministic(x)
        return float(torch.min(critics[0](x, action), critics[1](x, action))[0, 0])

    return Teacher(env_id, "sac", obs_dim, act_dim, policy, value, source, card or {})


def _ppo_teacher(state: dict[str, Any], env_id, source, card=None) -> Teacher:
    from .algos.ppo import Agent, RunningMeanStd, normalize_obs

    agent = Agent(int(state["obs_dim"]), int(state["act_dim"]))
    agent.load_state_dict(state["agent"])
    agent.eval()
    obs_rms = RunningMeanStd()
    obs_rms.load_state_dict(state["obs_rms"])  # saved with the model: part of the policy
    low, high = state["low"].numpy(), state["high"].numpy()

    def features(obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(normalize_obs(np.asarray(obs, np.float64).reshape(-1), obs_rms))[
            None
        ]

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return np.clip(agent.actor_mean(features(obs))[0].numpy(), low, high)

    @torch.no_grad()
    def value(obs: np.ndarray) -> float:
        return float(agent.get_value(features(obs))[0, 0])

    return Teacher(
        env_id,
        "ppo",
        int(state["obs_dim"]),
        int(state["act_dim"]),
        policy,
        value,
        source,
        card or {},
    )


def _load_own(path: Path) -> Teacher:
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
        algorithm = state["algorithm"]
        card_path = path.with_suffix(".json")
        card = json.loads(card_path.read_text()) if card_path.exists() else {}
        if algorithm == "td3":
            return _td3_teacher(state["actor"], state["qf1"], state["env_id"], str(path), card)
        if algorithm == "sac":
            return _sac_teacher(
                state["actor"], state["qf1"], state["qf2"], state["env_id"], str(path), card
            )
        if algorithm == "ppo":
            return _ppo_teacher(state, state["env_id"], str(path), card)
    except TeacherError:
        raise
    except Exception as error:
        raise TeacherError(
            f"{path} is not a readable snapshotrl model ({type(error).__name__}: {error})"
        ) from None
    raise TeacherError(f"{path}: teachers trained with {algorithm!r} cannot be loaded yet")


def _load_cleanrl(path: Path, env_id: str | None) -> Teacher:
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:
        raise TeacherError(
            f"{path} is not a readable CleanRL model ({type(error).__name__}: {error})"
        ) from None
    if (
        isinstance(saved, (tuple, list))
        and len(saved) == 3
        and all(isinstance(s, dict) for s in saved)
    ):
        actor_state, qf1_state, _ = saved  # td3_continuous_action: (actor, qf1, qf2)
        if "fc_mu.weight" in actor_state and "fc3.weight" in qf1_state:
            try:
                return _td3_teacher(actor_state, qf1_state, env_id, str(path))
            except Exception as error:
                raise TeacherError(f"{path}: the TD3 networks do not load ({error})") from None
    raise TeacherError(
        f"{path}: not a CleanRL TD3 model (expected a tuple of actor, qf1, qf2 state dicts)"
    )


def _load_sb3(path: Path, env_id: str | None, trust_pickle: bool | None = None) -> Teacher:
    from . import sb3_teacher

    if env_id is None:
        raise TeacherError(
            f"{path}: a Stable-Baselines3 zip is read with the env's spaces: give its env id"
        )
    try:
        algo, state, activation = sb3_teacher.read(path)
    except sb3_teacher.NotUnderstood as why:
        if not trust_pickle_given(trust_pickle):
            raise TeacherError(
                f"{path}: {why}, so it can only be read by unpickling it, which runs any code the file "
                f"carries; if you made this file yourself, pass --trust-pickle (or set {TRUST_PICKLE_VARIABLE}=1)"
            ) from None
        return _load_sb3_trusted(path, env_id)
    except ValueError as error:
        raise TeacherError(
            f"{path} is {error}" if str(error).startswith("not ") else f"{path}: {error}"
        ) from None
    env = gym.make(env_id)
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise TeacherError(
            f"{path}: only continuous (Box) action spaces are supported, {env_id} has {space}"
        )
    try:
        act, value_of = sb3_teacher.networks(algo, state, activation, space.low, space.high)
    except sb3_teacher.NotUnderstood as why:
        raise TeacherError(f"{path}: {why}") from None
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(space.shape))
    first = state["actor.mu.0.weight" if algo == "td3" else "actor.latent_pi.0.weight" if algo == "sac"
                 else "mlp_extractor.policy_net.0.weight"]  # fmt: skip
    if first.shape[1] != obs_dim:
        raise TeacherError(f"{path} takes {first.shape[1]} observations, {env_id} has {obs_dim}")
    if sb3_teacher.action_size(algo, state) != act_dim:
        raise TeacherError(
            f"{path} gives {sb3_teacher.action_size(algo, state)} actions, {env_id} takes {act_dim}"
        )

    def tensor(obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1))

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        return act(tensor(obs))[0].numpy().reshape(space.shape)

    @torch.no_grad()
    def value(obs: np.ndarray) -> float:
        return float(value_of(tensor(obs))[0, 0])

    return Teacher(env_id, algo, obs_dim, act_dim, policy, value, str(path))


def _load_sb3_trusted(path: Path, env_id: str) -> Teacher:
    """SB3's own loader, which unpickles the file: only with the user's opt-in."""
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise TeacherError(
            "loading this Stable-Baselines3 .zip needs stable-baselines3 installed"
        ) from None
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            module = str(
                json.loads(archive.read("data")).get("policy_class", {}).get("__module__", "")
            )
    except Exception as error:
        raise TeacherError(f"{path} is not a readable Stable-Baselines3 model ({error})") from None
    kind = next(
        (k for k in ("td3", "sac", "ppo") if f".{k}." in module),
        "ppo" if "common" in module else None,
    )
    if kind is None:
        raise TeacherError(
            f"{path}: only TD3, SAC and PPO Stable-Baselines3 models are supported ({module})"
        )
    model = getattr(sb3, kind.upper()).load(path, device="cpu")
    policy_net = model.policy

    def policy(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    @torch.no_grad()
    def value(obs: np.ndarray) -> float:
        x, _ = policy_net.obs_to_tensor(obs)
        if kind == "ppo":
            return float(policy_net.predict_values(x)[0, 0])
        if kind == "td3":
            return float(policy_net.critic(x, policy_net.actor(x))[0][0, 0])
        action = policy_net.actor(x, deterministic=True)  # SAC: its deterministic action
        return float(torch.min(*policy_net.critic(x, action))[0, 0])

    obs_dim = int(np.prod(model.observation_space.shape))
    act_dim = int(np.prod(model.action_space.shape or (1,)))
    return Teacher(env_id, kind, obs_dim, act_dim, policy, value, str(path))


def _hub_file(source: str) -> Path:
    """Download (or find in the local cache) a CleanRL model on the Hugging Face hub."""
    repo = source[len("hf://") :].strip("/")
    if repo.count("/") != 1:
        raise TeacherError(f"{source}: expected hf://<org>/<repo>")
    try:
        from huggingface_hub import hf_hub_download
    except ImportError:
        raise TeacherError(
            "hf:// teachers need huggingface_hub installed (pip install huggingface_hub)"
        ) from None
    # CleanRL names its repos <env>-<exp_name>-seed<n> and the file <exp_name>.cleanrl_model.
    name = repo.split("/")[1]
    parts = name.split("-")
    exp_name = "-".join(parts[2:-1]) if len(parts) >= 4 else name
    filename = f"{exp_name}.cleanrl_model"
    try:  # the local cache first: no network needed, and no waiting for one
        return Path(hf_hub_download(repo_id=repo, filename=filename, local_files_only=True))
    except Exception:
        pass
    endpoint = _unreachable_hub()
    if endpoint:  # fail now, not after the hub client's retries (half a minute)
        raise TeacherError(
            f"could not fetch {source}: {endpoint} cannot be reached (no network?); "
            "download it elsewhere and pass the file's path"
        )
    try:
        return Path(hf_hub_download(repo_id=repo, filename=filename))
    except Exception as error:
        raise TeacherError(
            f"could not fetch {source} ({type(error).__name__}: {error}); "
            "without network access, download it elsewhere and pass the file's path"
        ) from None


def _unreachable_hub() -> str | None:
    """The hub's address if it cannot be reached within a few seconds, else None."""
    import socket
    from urllib.parse import urlparse

    from huggingface_hub import constants

    url = urlparse(constants.ENDPOINT)
    try:
        socket.create_connection((url.hostname, url.port or 443), timeout=3).close()
    except OSError:
        return constants.ENDPOINT
    return None


def _env_from_repo(source: str) -> str | None:
    name = source.rstrip("/").split("/")[-1]
    parts = name.split("-")
    return "-".join(parts[:2]) if len(parts) >= 2 and parts[1].startswith("v") else None


def load_teacher(
    source: str | os.PathLike,
    env_id: str | None = None,
    trust_pickle: bool | None = None,
    algorithm: str | None = None,
) -> Teacher:
    """A teacher from ``builtin``, our ``model.pt``, a CleanRL file or ``hf://`` repo, or an SB3 zip.

    ``algorithm`` is the student's: plain ``builtin`` means its algorithm's shipped teacher where
    the env has one (else TD3's); the teacher's ``source`` then says which (``builtin:ppo``).

    No file is unpickled: our models and CleanRL's are read with ``torch.load(weights_only=True)``
    and SB3 zips as :mod:`snapshotrl.sb3_teacher` says. An SB3 zip that cannot be read that way
    is refused unless ``trust_pickle`` (default: the ``SNAPSHOTRL_TRUST_PICKLE=1`` environment
    variable) lets SB3's own loader unpickle it.

    Raises:
        TeacherError: unknown source, unreadable file, or (with ``env_id``) a teacher for another env.
    """
    text = str(source)
    if parse_builtin(text) is not None:
        if env_id is None:
            raise TeacherError(f"the {text} teacher needs the env id it is for")
        try:
            resolved = builtin_source(env_id, algorithm, text)
        except ValueError as error:
            raise TeacherError(str(error)) from None
        teacher = _load_own(builtin_model(env_id, algorithm, text))
        teacher.source = resolved
    elif text.startswith("hf://"):
        teacher = _load_cleanrl(_hub_file(text), env_id or _env_from_repo(text))
        teacher.source = text
    else:
        path = Path(text)
        if not path.is_file():
            raise TeacherError(f"no teacher file at {path}")
        if path.suffix == ".zip":
            teacher = _load_sb3(path, env_id, trust_pickle)
        elif path.suffix == ".cleanrl_model":
            teacher = _load_cleanrl(path, env_id)
        else:
            teacher = _load_own(path)
    if env_id is not None and teacher.env_id is not None and teacher.env_id != env_id:
        raise TeacherError(
            f"the teacher {teacher.source} was trained on {teacher.env_id}, not {env_id}"
        )
    if env_id is not None:
        teacher.env_id = env_id
    return teacher


def evaluate_teacher(teacher: Teacher, episodes: int = 10, seed: int = 0) -> tuple[float, float]:
    """Mean and standard deviation of the return over ``episodes`` deterministic episodes."""
    from .algos.envs import make_env
    from .algos.evaluation import evaluate

    env = make_env(teacher.env_id)
    teacher.check_env(env)
    returns, _ = evaluate(teacher.policy, env, episodes, seed)
    env.close()
    return float(returns.mean()), float(returns.std())


def export_checkpoint(
    run_dir: str | os.PathLike,
    out: str | os.PathLike,
    best: bool = False,
    step: int | None = None,
) -> Path:
    """Turn a run into a teacher model file: its latest checkpoint (TD3; for a run still
    going), with ``best`` the model of its best evaluation so far, or with ``step`` the model
    of its evaluation at that step, kept with ``keep_models`` (any algorithm)."""
    from .algos.checkpoint import save_atomic

    run, out = RunDir(run_dir), Path(out)
    run_dir = run.root
    if best and step is not None:
        raise TeacherError("give --best or --step, not both")
    if step is not None:
        path = run.kept_model(step)
        if not path.exists():
            kept = sorted(int(p.stem.split("_")[1]) for p in run.models.glob("model_*.pt"))
            raise TeacherError(
                f"{run_dir} kept no model at step {step}; "
                + (
                    f"it kept: {', '.join(map(str, kept))}"
                    if kept
                    else "it kept none (train with --keep-models N)"
                )
            )
        model = torch.load(path, weights_only=True, map_location="cpu")
    elif best:
        path = run.best_model
        if not path.exists():
            raise TeacherError(
                f"{run_dir} has no best_model.pt (runs write it from their first evaluation on)"
            )
        model = torch.load(path, weights_only=True, map_location="cpu")
    else:
        state = torch.load(run.checkpoint, weights_only=True, map_location="cpu")
        config = run.read_config() or {}
        if config.get("algorithm") != "td3":
            raise TeacherError(
                f"{run_dir}: only TD3 checkpoints can be exported; use --best for other runs"
            )
        from .algos.ensemble import member_state_dict

        modules = state["modules"]
        if "critics" not in modules:
            raise TeacherError(
                f"{run_dir}: this checkpoint is from an older snapshotrl (separate qf1/qf2); "
                "export its best_model.pt with --best, or resume it with the version that wrote it"
            )
        actor = modules["actor"]
        scale, bias = actor["action_scale"], actor["action_bias"]
        init_steps, history = _started_from(run_dir, config.get("init_from") or "")
        model = {
            "algorithm": "td3",
            "env_id": config["env_id"],
            "env_kwargs": json.dumps(config["env_kwargs"]),
            "obs_dim": int(actor["fc1.weight"].shape[1]),
            "act_dim": int(actor["fc_mu.weight"].shape[0]),
            "low": bias - scale,
            "high": bias + scale,
            "steps": init_steps + int(state["step"]),
            "seed": int(config["seed"]),
            "trained_from": history,
            "actor": actor,
            "qf1": member_state_dict(modules["critics"], 0),
            "qf2": member_state_dict(modules["critics"], 1),
        }
    out.parent.mkdir(parents=True, exist_ok=True)
    save_atomic(model, out)
    return out


def export_buffer(
    run_dir: str | os.PathLike, model: str | os.PathLike, transitions: int
) -> tuple[Path, int]:
    """Write ``transitions`` transitions drawn from a TD3 or SAC run's replay buffer (its
    latest checkpoint's) next to the model exported from it, as ``NAME.buffer.npz``: what a
    run going on from that model starts its buffer with (``init_buffer``). Returns the file
    and how many it holds (all the buffer's, if it has fewer)."""
    from .algos.buffer import SAMPLE_SUFFIX, write_sample
    from .algos.config import ALGORITHMS, config_type

    run = RunDir(run_dir)
    config = run.read_config() or {}
    algorithm = config.get("algorithm")
    if (
        algorithm not in ALGORITHMS
        or "init_buffer" not in config_type(algorithm).__dataclass_fields__
    ):
        raise TeacherError(
            f"{run.root} is a {config.get('algorithm') or 'unknown'} run: only TD3 and SAC runs "
            "keep a replay buffer"
        )
    if not run.checkpoint.exists():
        raise TeacherError(f"{run.root} has no checkpoint.pt, which holds its replay buffer")
    state = torch.load(run.checkpoint, weights_only=True, map_location="cpu")
    path = Path(model).with_suffix(SAMPLE_SUFFIX)
    try:
        count = write_sample(state["buffer"], path, transitions, config["env_id"])
    except ValueError as error:
        raise TeacherError(f"{run.root}: {error}") from None
    return path, count


def _started_from(run_dir: Path, init_from: str) -> tuple[int, str]:
    """(steps, history) of the model a run went on from with ``--init-from`` (none: 0, ""),
    for a model exported from its checkpoint, which keeps only the run's own steps."""
    if not init_from:
        return 0, ""
    from .algos.checkpoint import trained_from

    try:
        saved = torch.load(init_from, weights_only=True, map_location="cpu")
    except Exception:  # gone, moved, or not a model: its steps cannot be counted in
        raise TeacherError(
            f"{run_dir} went on from {init_from}, which cannot be read from here to count its "
            "steps in: export with --best (the run's own models record them), or from where "
            "that path leads"
        ) from None
    return trained_from(init_from, saved if isinstance(saved, dict) else {})


def write_card(
    model_path: Path, teacher: Teacher, steps: int, seed: int, episodes: int = 10, **history: str
) -> dict[str, Any]:
    """Evaluate the teacher and write its card (JSON) next to the model.

    The episodes start from seeds 0, 1, ..., which training's evaluations never use, so the
    card is a fair estimate also for a model chosen as a run's best. ``history`` entries with
    a value (``trained_from``, ``selected``) are added as they are.
    """
    mean, std = evaluate_teacher(teacher, episodes)
    card = {
        "env_id": teacher.env_id,
        "algorithm": teacher.algorithm,
        "steps": steps,
        "seed": seed,
        "eval_episodes": episodes,
        "eval_return_mean": round(mean, 2),
        "eval_return_std": round(std, 2),
        "values": VALUES[teacher.algorithm],
        **{key: value for key, value in history.items() if value},
    }
    model_path.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    return card
