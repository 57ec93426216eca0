"""PPO's update on one rollout: the torch reference (``ppo.update``) against the numpy
transcription the CPU runs (``ppo_numpy.numpy_update``).

    python benchmarks/ppo_update.py [--threads 1] [--repeats 5]

One rollout of 2,048 steps, the paper's PPO table (10 epochs of 32 minibatches of 64: 320
optimizer steps), for Hopper-v4's shapes (obs 11, act 3) and Humanoid-v4's (obs 376, act 17).
Prints the CPU time of this process per rollout's update (the median of ``--repeats``; CPU time,
so that another process on the other core disturbs it less than wall time would).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from snapshotrl.algos import ppo, ppo_numpy
from snapshotrl.algos.torch_utils import adam, set_up_torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    config = ppo.PPOConfig(threads=args.threads)
    set_up_torch(config)  # torch's threads and numpy's BLAS threads
    n = config.num_steps
    print(f"torch {torch.__version__}, numpy {np.__version__}, {args.threads} thread(s)")
    print("shapes (obs, act) | torch update, s | numpy update, s | speed-up")
    for obs_dim, act_dim in ((11, 3), (376, 17)):
        g = torch.Generator().manual_seed(0)
        rollout = {
            "obs": torch.randn(n, obs_dim, generator=g),
            "actions": torch.randn(n, act_dim, generator=g),
            "logprobs": torch.randn(n, generator=g) - 3,
            "values": torch.randn(n, generator=g),
            "advantages": torch.randn(n, generator=g),
            "returns": torch.randn(n, generator=g),
        }
        arrays = {name: tensor.numpy() for name, tensor in rollout.items()}
        agent = ppo.Agent(obs_dim, act_dim)
        optimizer = adam(agent.parameters(), config.learning_rate, eps=1e-5)
        ways = {
            "torch": lambda: ppo.update(agent, optimizer, rollout, config, torch.Generator()),
            "numpy": lambda: ppo_numpy.numpy_update(
                agent, optimizer, arrays, config, torch.Generator()
            ),
        }
        seconds = {}
        for name, run in ways.items():
            run()  # warm-up
            times = []
            for _ in range(args.repeats):
                start = time.process_time()
                run()
                times.append(time.process_time() - start)
            seconds[name] = float(np.median(times))
        print(
            f"({obs_dim}, {act_dim}) | {seconds['torch']:.3f} | {seconds['numpy']:.3f} | "
            f"{seconds['torch'] / seconds['numpy']:.2f}x"
        )


if __name__ == "__main__":
    main()
