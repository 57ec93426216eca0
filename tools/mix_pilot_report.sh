#!/bin/bash
# The mixed-starts pilot's own report: baseline, s3rl and every s3rl+mix / s3rl+stall run on the
# pilot's two envs (HalfCheetah-v4, Walker2d-v4) only, so that each variant gets its
# "mean of 2 envs" row (docs/experiments.md). The mixed variants' seeds 1-3 only, the pilot's
# (against all of baseline's and s3rl's): the rule that ended the s3rl+stall pilot compared it
# with the constant 0.5 on the same seeds, before the constant's seeds 4-5 were run.
# Usage: bash tools/mix_pilot_report.sh [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-mix-pilot-report}
runs=$(mktemp -d)
trap 'rm -rf "$runs"' EXIT
for d in results/reproduction/{HalfCheetah,Walker2d}-v4__td3__{{baseline,s3rl}__seed[0-9],{s3rl+mix,s3rl+stall}__seed[123]{,__*}}; do
  [ -d "$d" ] && ln -s "$PWD/$d" "$runs/"
done
.venv/bin/snapshotrl report "$runs" --out "$out" --references report/reference_scores.json --no-paper > /dev/null
sed -n '/### Mixed starts/,/### Figures/p' "$out/report.md"
