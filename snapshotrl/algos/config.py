"""Every setting of a run, described once: the config dataclasses of TD3, SAC and PPO.

A field's docstring is its help text; its metadata (:func:`setting`) says what kind of setting
it is and which values it takes. Everything that treats settings differently reads it from
here: the command-line flags (``cli_args``), the sweep's checks and variant tags, and the rule
for what a resumed run may change (``snapshotrl.runs``). Fields declared without
:func:`setting` are algorithm hyper-parameters (an integer one counts something: at least 1).

This module needs no torch, so that sweeps and reports can read configs without it.

>>> sorted(f.name for f in dataclasses.fields(TD3Config) if kind_of(f) == METHOD)
['clusters', 'jsrl_curriculum', 'jsrl_horizon', 'jsrl_stages', 'jsrl_teacher_samples', 'jsrl_tolerance', 'mix_from', 'mix_to', 'phase_steps', 'stall_window', 'truncate']
>>> check_settings(TD3Config, "td3", {"learning_starts": 0.0, "seed": 3e0})
{'learning_starts': 0, 'seed': 3}
>>> check_settings(TD3Config, "td3", {"batch_size": 0})
Traceback (most recent call last):
ValueError: batch_size must be a positive integer, got 0
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import Any

from ..checks import check_count

# The kinds of setting.
IDENTITY = "identity"  # what the run is (env, seed, method, ...): never changed on resume
LENGTH = "length"  # total_timesteps: a resume may extend it where the algorithm allows
PROTOCOL = "protocol"  # how it is measured and saved: no variant tag, never changed on resume
EXECUTION = "execution"  # how it is executed (device, threads): may differ on resume, no tag
METHOD = "method"  # S3RL's and JSRL's parameters: a tag (K3, T50) when the method uses them
HYPER = "hyper"  # the default: hyper-parameters, env kwargs, numerics: a tag when off its default


def setting(
    default: Any = dataclasses.MISSING,
    *,
    kind: str = HYPER,
    minimum: int | None = None,
    choices: tuple[str, ...] = (),
    tag: str = "",
    extendable: bool = False,
    recorded: bool = True,
    named: bool = False,
    bounds: tuple[float, float] | None = None,
    before: tuple[str, Any] | None = None,
    factory: Any = dataclasses.MISSING,
) -> Any:
    """A config field with what the rest of the package needs to know about it.

    ``minimum``: the smallest integer it takes (by default 1 for an integer hyper-parameter or
    count); ``choices``: the strings it takes; ``tag``: its short name in variant tags (``K``);
    ``extendable``: a longer value may be given on resume (total_timesteps of TD3 and SAC);
    ``recorded=False``: left out of ``config.json`` (the output path: a machine's path);
    ``named``: off its default it makes another version of the method, whose name in reports
    always says so (jsrl without teacher samples), even where every run of the method has it;
    ``bounds``: the closed range a number must lie in (a probability: ``(0, 1)``);
    ``before=(method, value)``: runs of ``method`` made before the setting existed behaved as
    ``value`` (not as its default), which is what a ``config.json`` without it is read as.
    """
    metadata = {
        "kind": kind,
        "minimum": minimum,
        "choices": choices,
        "tag": tag,
        "extendable": extendable,
        "recorded": recorded,
        "named": named,
        "bounds": bounds,
        "before": before,
    }
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


@dataclass
class RunConfig:
    """What every run has, whatever its algorithm: env, method, protocol, files.

    Each algorithm's config (TD3Config, SACConfig, PPOConfig) adds its hyper-parameters.
    """

    env_id: str = setting("Hopper-v4", kind=IDENTITY)
    """the id of the environment"""
    env_kwargs: dict[str, Any] = setting(factory=dict)  # not in the run's name: in its tag
    """keyword arguments for gym.make"""
    seed: int = setting(1, kind=IDENTITY, minimum=0)
    """seed of the run (networks, exploration, env)"""
    total_timesteps: int = setting(1_000_000, kind=LENGTH, extendable=True)
    """total environment steps"""
    method: str = setting("baseline", kind=IDENTITY)
    """baseline, baseline+stt, srl, srl-paper, srl+sc, srl+stt, s3rl, s3rl+mix, s3rl+stall
    (those with srl or s3rl need snapshots) or jsrl (needs a teacher)"""
    clusters: int = setting(6, kind=METHOD, tag="K")
    """K, the number of value clusters of Status Classification"""
    truncate: int = setting(100, kind=METHOD, tag="T")
    """T, the length of Student Trajectory Truncation"""
    phase_steps: int = setting(100_000, kind=METHOD, minimum=0, tag="phase")
    """steps of the snapshot phase (weaning after); for jsrl, the student steps after which
    the roll-ins stop, whatever the curriculum's stage"""
    mix_from: float = setting(0.0, kind=METHOD, tag="from", bounds=(0.0, 1.0))
    """s3rl+mix: the chance that a reset at the phase's start is a plain one (not a snapshot)"""
    mix_to: float = setting(1.0, kind=METHOD, tag="to", bounds=(0.0, 1.0))
    """s3rl+mix: the same chance at the phase's end (linear in between; equal: a constant)"""
    stall_window: int = setting(5, kind=METHOD, tag="window")
    """s3rl+stall: plain episodes in each of the two means compared after every plain episode
    of the phase; snapshot starts follow one whose mean is not higher than the one before"""
    jsrl_horizon: int = setting(0, kind=METHOD, minimum=0, tag="h")
    """jsrl: the teacher's roll-in at the start of the curriculum (0: half the env's time limit)"""
    jsrl_stages: int = setting(10, kind=METHOD, tag="stages")
    """jsrl: stages of the curriculum, each with a shorter roll-in"""
    jsrl_curriculum: str = setting(
        "return",
        kind=METHOD,
        choices=("return", "steps"),
        tag="curriculum-",
        named=True,
        before=("jsrl", "steps"),
    )
    """jsrl: when to move to the next stage: return (JSRL's rule: when the combined policy's
    evaluation return reaches the best so far less jsrl_tolerance of it) or steps (a fixed
    schedule, phase_steps / jsrl_stages student steps a stage)"""
    jsrl_tolerance: float = setting(0.05, kind=METHOD, tag="tolerance", bounds=(0.0, 0.999))
    """jsrl, return curriculum: how far below the best return a stage may be and still pass"""
    jsrl_teacher_samples: bool = setting(
        True, kind=METHOD, tag="teacher-samples", named=True, before=("jsrl", False)
    )
    """jsrl, TD3 and SAC: put the teacher's roll-in transitions in the replay buffer, as JSRL
    does (PPO is on-policy: they are never its samples)"""
    eval_every: int = setting(5_000, kind=PROTOCOL)
    """evaluate every this many steps (and at step 0)"""
    eval_episodes: int = setting(3, kind=PROTOCOL)
    """deterministic episodes per evaluation"""
    checkpoint_every: int = setting(25_000, kind=PROTOCOL)
    """save a checkpoint every this many steps"""
    keep_models: int = setting(0, kind=EXECUTION, minimum=0)
    """keep the model of every evaluation at a multiple of this many steps, in
    models/model_<step>.pt (0: none): teachers of several levels from one run"""
    out: str = setting("runs/run", kind=EXECUTION, recorded=False)
    """directory of the run's files"""
    device: str = setting("cpu", kind=EXECUTION)
    """torch device: cpu or cuda"""
    threads: int = setting(0, kind=EXECUTION, minimum=0)
    """threads of torch and of numpy's BLAS (0: their defaults)"""
    matmul_precision: str = setting("highest", choices=("highest", "high", "medium"))
    """float32 matrix products: highest (exact float32), or high/medium to let torch use TF32 or
    bfloat16 products (GPUs; CPUs with AMX): faster, and no longer the same numbers"""
    progress: bool = setting(True, kind=EXECUTION)
    """show a progress bar on a terminal"""
    track: bool = setting(False, kind=EXECUTION)
    """log to Weights & Biases too, as CleanRL's --track does (pip install wandb; with
    WANDB_MODE=offline it needs no network)"""
    wandb_project: str = setting("snapshotrl", kind=EXECUTION)
    """the Weights & Biases project of --track"""


@dataclass
class TD3Config(RunConfig):
    """TD3's hyper-parameters, CleanRL's defaults; the run's own settings are in RunConfig."""

    learning_rate: float = 3e-4
    """the learning rate of both optimizers"""
    buffer_size: int = 1_000_000
    """the replay memory buffer size"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """the batch size of samples from the replay memory"""
    policy_noise: float = 0.2
    """the scale of policy noise (target policy smoothing)"""
    exploration_noise: float = 0.1
    """the scale of exploration noise"""
    learning_starts: int = setting(25_000, minimum=0)
    """timestep to start learning (uniform random actions before)"""
    policy_frequency: int = 2
    """the frequency of training the policy (delayed)"""
    noise_clip: float = 0.5
    """noise clip parameter of the target policy smoothing regularization"""
    init_from: str = setting("", kind=IDENTITY)
    """fine-tune the actor and critics of this TD3 model.pt (same env): targets start as copies,
    optimizers fresh, the replay buffer fresh or init_buffer's, and the learning_starts steps act
    with the loaded actor and exploration noise instead of at random"""
    init_buffer: str = setting("", kind=IDENTITY)
    """start the replay buffer with the transitions of this sample file (NAME.buffer.npz, from
    `teacher export --buffer N`), as a run going on from init_from should"""


@dataclass
class SACConfig(RunConfig):
    """SAC's hyper-parameters, CleanRL's defaults; the run's own settings are in RunConfig."""

    buffer_size: int = 1_000_000
    """the replay memory buffer size"""
    gamma: float = 0.99
    """the discount factor gamma"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """the batch size of samples from the replay memory"""
    learning_starts: int = setting(5_000, minimum=0)
    """timestep to start learning (uniform random actions before)"""
    policy_lr: float = 3e-4
    """the learning rate of the policy network optimizer"""
    q_lr: float = 1e-3
    """the learning rate of the Q network optimizer"""
    policy_frequency: int = 2
    """the frequency of training the policy (delayed)"""
    target_network_frequency: int = 1
    """the frequency of updates of the target networks"""
    alpha: float = 0.2
    """entropy regularization coefficient, without autotune (autotuning starts from 1, as
    CleanRL's does; a fine-tuned model's from where it left it)"""
    autotune: bool = True
    """automatic tuning of the entropy coefficient"""
    init_from: str = setting("", kind=IDENTITY)
    """fine-tune the actor and critics of this SAC model.pt (same env): targets start as copies,
    optimizers fresh, the replay buffer fresh or init_buffer's, the entropy coefficient where the
    model left it (alpha for models saved before it was kept), and the learning_starts steps act
    with the loaded actor instead of at random"""
    init_buffer: str = setting("", kind=IDENTITY)
    """start the replay buffer with the transitions of this sample file (NAME.buffer.npz, from
    `teacher export --buffer N`), as a run going on from init_from should"""


@dataclass
class PPOConfig(RunConfig):
    """PPO's hyper-parameters, CleanRL's defaults; the run's own settings are in RunConfig."""

    total_timesteps: int = setting(1_000_000, kind=LENGTH)  # its learning-rate schedule spans it
    """total environment steps (rounded down to whole rollouts)"""
    learning_rate: float = 3e-4
    """the learning rate of the optimizer"""
    num_steps: int = 2048
    """the number of steps per policy rollout"""
    anneal_lr: bool = True
    """anneal the learning rate linearly to zero"""
    gamma: float = 0.99
    """the discount factor gamma"""
    gae_lambda: float = 0.95
    """the lambda of the general advantage estimation"""
    num_minibatches: int = 32
    """the number of mini-batches"""
    update_epochs: int = 10
    """the K epochs to update the policy"""
    norm_adv: bool = True
    """advantages normalization"""
    clip_coef: float = 0.2
    """the surrogate clipping coefficient"""
    clip_vloss: bool = True
    """use a clipped loss for the value function"""
    ent_coef: float = 0.0
    """coefficient of the entropy"""
    vf_coef: float = 0.5
    """coefficient of the value function"""
    max_grad_norm: float = 0.5
    """the maximum norm for the gradient clipping"""
    target_kl: float = 0.0
    """the target KL divergence threshold (0: none)"""
    phase_normalisation: str = setting(
        "update", kind=METHOD, choices=("update", "frozen"), tag="norm-"
    )
    """what the phase's episodes (from snapshots, cut by STT, or jsrl's roll-ins: those not
    counted as real episodes) do to the running observation and reward statistics: update them
    as every step does (update, CleanRL's wrappers), or leave them as they are (frozen: only
    real episodes move them, so an s3rl student's statistics start at weaning)"""
    checkpoint_every: int = setting(25_000, kind=PROTOCOL)
    """save a checkpoint at the first rollout boundary after every this many steps"""


CONFIGS = {"td3": TD3Config, "sac": SACConfig, "ppo": PPOConfig}
ALGORITHMS = tuple(CONFIGS)


def algorithm_of(config: Any) -> str:
    """The algorithm a config (TD3Config, SACConfig, PPOConfig) is for."""
    for algo, kind in CONFIGS.items():
        if type(config) is kind:
            return algo
    raise TypeError(f"{type(config).__name__} is not the config of an algorithm")


def config_type(algo: str) -> type:
    """The config dataclass of an algorithm."""
    try:
        return CONFIGS[algo]
    except KeyError:
        raise ValueError(
            f"unknown algorithm {algo!r}; choose one of {', '.join(ALGORITHMS)}"
        ) from None


# --------------------------------------------------------------------------------------
# What the metadata says


def kind_of(f: dataclasses.Field) -> str:
    return f.metadata.get("kind", HYPER)


def minimum_of(f: dataclasses.Field) -> int | None:
    """The smallest value of an integer field (1 unless declared)."""
    if str(f.type) != "int":
        return None
    declared = f.metadata.get("minimum")
    return 1 if declared is None else declared


def fields_of(config: Any) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(config)}


def defaults(config: Any) -> dict[str, Any]:
    """The default value of every field of a config class."""
    return {
        f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        for f in dataclasses.fields(config)
    }


def names_of_kind(config: Any, *kinds: str) -> set[str]:
    return {f.name for f in dataclasses.fields(config) if kind_of(f) in kinds}


def tag_name(config: Any, name: str) -> str:
    """How a setting shows in a variant tag: its short name, or its own."""
    f = fields_of(config).get(name)
    return (f.metadata.get("tag") if f is not None else "") or name


TEACHER_SAMPLES = ("td3", "sac")  # the algorithms that put jsrl's roll-ins in their replay buffer


def with_earlier_values(record: dict[str, Any]) -> dict[str, Any]:
    """A ``config.json`` record with the settings it lacks because they did not exist yet,
    where the run behaved otherwise than their default (``setting(before=...)``): a jsrl run
    from before JSRL as published is read as ``jsrl_curriculum="steps"``,
    ``jsrl_teacher_samples=False``. Other missing settings mean their defaults, as before.

    >>> with_earlier_values({"algorithm": "td3", "method": "jsrl"})["jsrl_curriculum"]
    'steps'
    >>> "jsrl_curriculum" in with_earlier_values({"algorithm": "td3", "method": "s3rl"})
    False
    """
    if record.get("algorithm") not in CONFIGS:
        return record
    filled = dict(record)
    for f in dataclasses.fields(CONFIGS[record["algorithm"]]):
        before = f.metadata.get("before")
        if before and f.name not in filled and record.get("method") == before[0]:
            filled[f.name] = before[1]
    return filled


def named_settings(config: Any) -> set[str]:
    """The settings that, off their defaults, always show in a variant's name."""
    return {f.name for f in dataclasses.fields(config) if f.metadata.get("named")}


def extendable(config: Any) -> bool:
    """Whether a resumed run of this config may be given more total_timesteps."""
    return bool(fields_of(config)["total_timesteps"].metadata.get("extendable"))


def record(config: Any, algo: str) -> dict[str, Any]:
    """What ``config.json`` holds: the algorithm and every recorded setting (no machine paths)."""
    return {
        "algorithm": algo,
        **{
            f.name: getattr(config, f.name)
            for f in dataclasses.fields(config)
            if f.metadata.get("recorded", True)
        },
    }


def check_settings(config: Any, algo: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` checked against the fields of ``config``: unknown names, values of the wrong
    type and values out of range are one-line errors, so a sweep refuses them before it starts
    rather than in each run. Integral floats become ints (``1e5`` in a TOML file, or a JSON
    value on the command line, is 100000 steps)."""
    fields = fields_of(config)
    unknown = set(settings) - set(fields)
    if unknown:
        raise ValueError(f"{algo} has no setting {', '.join(sorted(unknown))}")
    checked = dict(settings)
    for name, value in settings.items():
        f = fields[name]
        kind = str(f.type)
        if kind == "int":
            if (
                isinstance(value, numbers.Real)
                and not isinstance(value, bool)
                and float(value).is_integer()
            ):
                value = checked[name] = int(value)  # 3e5, or a numpy integer
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            check_count(name, value, minimum_of(f))
        elif kind == "float":
            if not isinstance(value, numbers.Real) or isinstance(value, bool):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not isinstance(value, (int, float)):
                checked[name] = float(value)  # a numpy float: plain, for config.json
            bounds = f.metadata.get("bounds")
            if bounds and not bounds[0] <= value <= bounds[1]:
                raise ValueError(
                    f"{name} must be between {bounds[0]} and {bounds[1]}, got {value!r}"
                )
        elif kind == "bool" and not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        elif kind == "str" and not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        elif kind.startswith("dict") and not isinstance(value, dict):
            raise ValueError(f"{name} must be a table of keyword arguments, got {value!r}")
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return checked


def make_config(algo: str, settings: dict[str, Any]) -> Any:
    """The config of ``algo`` with ``settings``, checked (see :func:`check_settings`)."""
    config = config_type(algo)
    return config(**check_settings(config, algo, settings))
