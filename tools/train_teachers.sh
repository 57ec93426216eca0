#!/usr/bin/env bash
# How the shipped teachers were trained, in the background with one torch thread each.
# Every stage resumes from its checkpoint when run again.
#
#   tools/train_teachers.sh scratch  ENV...  # TD3 stage 1: 325k steps from scratch, seed 1
#   tools/train_teachers.sh continue ENV...  # TD3 stage 2: 300k more steps, fine-tuning the
#                                            # shipped model (fresh replay buffer), 10-episode
#                                            # evaluations so that best_model.pt is well chosen
#   tools/train_teachers.sh ppo      ENV...  # PPO: one run of PPO_STEPS (default 3M) steps,
#                                            # seed PPO_SEED (default 1), 10-episode evaluations
#                                            # every 20k steps (PPO cannot be fine-tuned in
#                                            # stages: its learning rate anneals over the run)
# Then: snapshotrl teacher export runs/teachers/<stage>/<env> --best \
#         --out snapshotrl/builtin_teachers/<env>-<algo>.pt
# (the ppo stage's runs are in runs/teachers/ppo-seed<seed>/<env>)
set -e
cd "$(dirname "$0")/.."
stage=${1:?usage: $0 scratch|continue|ppo ENV...}; shift
envs=${*:-Hopper-v4 Walker2d-v4 HalfCheetah-v4}
for env in $envs; do
  algo=td3; seed=1
  case $stage in
    scratch) args=(--total-timesteps 325000) ;;
    continue) args=(--total-timesteps 300000 --eval-episodes 10
                    --init-from "${INIT_DIR:-snapshotrl/builtin_teachers}/$env-td3.pt") ;;
    ppo) algo=ppo; seed=${PPO_SEED:-1}
         args=(--total-timesteps "${PPO_STEPS:-3000000}" --eval-every 20000 --eval-episodes 10) ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
  folder=runs/teachers/$stage; [ "$stage" = ppo ] && folder=runs/teachers/ppo-seed$seed
  mkdir -p "$folder"
  out=$folder/$env
  resume=""; [ -f "$out/checkpoint.pt" ] && resume="--resume"
  nohup nice -n 10 .venv/bin/python -W ignore -m "snapshotrl.algos.$algo" --env-id "$env" \
    --seed "$seed" "${args[@]}" --threads 1 --no-progress --out "$out" $resume \
    > "$folder/$env.log" 2>&1 &
done
