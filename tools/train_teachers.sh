#!/usr/bin/env bash
# Then: snapshotrl teacher export runs/teachers/<env> --out snapshotrl/builtin_teachers/<env>-td3.pt
# Train (or resume) the shipped TD3 teachers in the background, one torch thread each.
cd "$(dirname "$0")/.."
mkdir -p runs/teachers
for env in Hopper-v4 Walker2d-v4 HalfCheetah-v4; do
  out=runs/teachers/$env
  resume=""; [ -f "$out/checkpoint.pt" ] && resume="--resume"
  nohup nice -n 10 .venv/bin/python -W ignore -m snapshotrl.algos.td3 --env-id "$env" --seed 1 \
    --total-timesteps 1000000 --threads 1 --no-progress --out "$out" $resume > "runs/teachers/$env.log" 2>&1 &
done
