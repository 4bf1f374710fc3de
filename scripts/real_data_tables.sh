#!/usr/bin/env bash
# The trained-model tables of docs/real_data.md: ApolloScape (file splits of the configs) and ETH/UCY
# (leave one scene out). Resumable: rerun the same script after an interruption; finished runs are
# skipped and an interrupted one continues from its last checkpoint. One thread per run (2-core machine).
# Usage: scripts/real_data_tables.sh [SHARED_DATA_DIR [apolloscape|ethucy|all]]   (default ../shared/data all)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-../shared/data}
PART=${2:-all}   # apolloscape | ethucy | all
export OMP_NUM_THREADS=1
APOLLO=(--data.root "$DATA/apolloscape/prediction_train" --data.predict_file "$DATA/apolloscape/prediction_test/prediction_test.txt")
if [[ $PART != ethucy ]]; then
# ApolloScape: every model once (seed 0), then two more seeds of the GRU with and without the plug-in
causaltraj sweep --configs configs/apolloscape/{cv,gru,gru_causal,cslstm,cslstm_causal,causaltraj_host,causaltraj}.yaml \
    --seeds 0 --max-time 00:00:05:00 --out runs/sweep/apolloscape -- "${APOLLO[@]}"
causaltraj sweep --configs configs/apolloscape/{gru,gru_causal}.yaml --seeds 1 2 --max-time 00:00:05:00 \
    --out runs/sweep/apolloscape -- "${APOLLO[@]}"
fi
if [[ $PART != apolloscape ]]; then
# ETH/UCY: train/val on every 3rd window of the other scenes, test on every window of the held-out scene
causaltraj sweep --configs configs/ethucy/{cv,gru,gru_causal}.yaml --seeds 0 --axis data.scene=eth,hotel,univ,zara1,zara2 \
    --max-time 00:00:02:00 --test-overrides=--data.window_stride=1 --metrics minADE_20 minFDE_20 minADE_1 minFDE_1 \
    --out runs/sweep/ethucy -- --data.root "$DATA/ethucy" --data.window_stride 3
fi
