#!/usr/bin/env bash
# The 6-epoch trained-model tables of docs/real_data.md, made with the configs as they were up to commit
# d192381 (StepLR, patience 3, `combine: learned`); at later commits the configs train to convergence, so
# rerun this script at d192381 to reproduce those tables.
# ApolloScape (file splits of the configs) and ETH/UCY
# (leave one scene out). Budgets are fixed epoch counts (early stopping may end a run sooner), so a
# rerun trains the same models whatever the machine's load. Resumable: rerun the same command after an
# interruption; finished runs are skipped and an interrupted one continues from its last checkpoint.
# One thread per run (a 2-core machine); the two parts can run side by side. Each summary.md ends with
# paired differences (X vs X_causal, native D vs E) over runs with the same seed and scene.
# Usage: scripts/real_data_tables.sh [DATA_DIR [apolloscape|ethucy|all]]   (default: data all; DATA_DIR holds
# apolloscape/ and ethucy/ in the layouts of docs/data/)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data}
PART=${2:-all}
export OMP_NUM_THREADS=1
APOLLO=(--data.root "$DATA/apolloscape/prediction_train" --data.predict_file "$DATA/apolloscape/prediction_test/prediction_test.txt")
if [[ $PART != ethucy ]]; then
  # train and validate on every 2nd window (overlapping windows carry little new information), test on every window
  A=(--test-overrides=--data.window_stride=1 --metrics WSADE WSFDE ADEv ADEp ADEb FDEv FDEp FDEb
     --pairs causaltraj_host:causaltraj --out runs/sweep/apolloscape)
  causaltraj sweep --configs configs/apolloscape/cv.yaml "${A[@]}" -- "${APOLLO[@]}"
  for seeds in 0 "1 2"; do
    # shellcheck disable=SC2086
    causaltraj sweep --configs configs/apolloscape/{gru,gru_causal,cslstm,cslstm_causal}.yaml --seeds $seeds "${A[@]}" \
        -- "${APOLLO[@]}" --data.window_stride 2 --trainer.max_epochs 6
    # shellcheck disable=SC2086
    causaltraj sweep --configs configs/apolloscape/{causaltraj_host,causaltraj}.yaml --seeds $seeds "${A[@]}" \
        -- "${APOLLO[@]}" --data.window_stride 2 --trainer.max_epochs 4
  done
fi
if [[ $PART != apolloscape ]]; then
  # train/val on every 3rd window of the other scenes, test on every window of the held-out scene
  E=(--axis data.scene=eth,hotel,univ,zara1,zara2 --test-overrides=--data.window_stride=1
     --metrics minADE_20 minFDE_20 minADE_1 minFDE_1 --pairs causaltraj_host:causaltraj --out runs/sweep/ethucy)
  causaltraj sweep --configs configs/ethucy/cv.yaml "${E[@]}" -- --data.root "$DATA/ethucy"
  for seeds in 0 "1 2"; do
    # shellcheck disable=SC2086
    causaltraj sweep --configs configs/ethucy/{gru,gru_causal,cslstm,cslstm_causal}.yaml --seeds $seeds "${E[@]}" \
        -- --data.root "$DATA/ethucy" --data.window_stride 3 --trainer.max_epochs 6
    # shellcheck disable=SC2086
    causaltraj sweep --configs configs/ethucy/{causaltraj_host,causaltraj}.yaml --seeds $seeds "${E[@]}" \
        -- --data.root "$DATA/ethucy" --data.window_stride 3 --trainer.max_epochs 4
  done
fi
