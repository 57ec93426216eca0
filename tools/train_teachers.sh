#!/usr/bin/env bash
# How the shipped TD3 teachers were trained, in the background with one torch thread each.
# Every stage resumes from its checkpoint when run again.
#
#   tools/train_teachers.sh scratch  ENV...  # stage 1: 325k steps from scratch, seed 1
#   tools/train_teachers.sh continue ENV...  # stage 2: 300k more steps, fine-tuning the
#                                            # shipped model (fresh replay buffer), 10-episode
#                                            # evaluations so that best_model.pt is well chosen
# Then: snapshotrl teacher export runs/teachers/<stage>/<env> --best \
#         --out snapshotrl/builtin_teachers/<env>-td3.pt
set -e
cd "$(dirname "$0")/.."
stage=${1:?usage: $0 scratch|continue ENV...}; shift
envs=${*:-Hopper-v4 Walker2d-v4 HalfCheetah-v4}
mkdir -p "runs/teachers/$stage"
for env in $envs; do
  out=runs/teachers/$stage/$env
  resume=""; [ -f "$out/checkpoint.pt" ] && resume="--resume"
  case $stage in
    scratch) args=(--total-timesteps 325000) ;;
    continue) args=(--total-timesteps 300000 --eval-episodes 10
                    --init-from "${INIT_DIR:-snapshotrl/builtin_teachers}/$env-td3.pt") ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
  nohup nice -n 10 .venv/bin/python -W ignore -m snapshotrl.algos.td3 --env-id "$env" --seed 1 \
    "${args[@]}" --threads 1 --no-progress --out "$out" $resume > "runs/teachers/$stage/$env.log" 2>&1 &
done
