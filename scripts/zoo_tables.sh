#!/usr/bin/env bash
# The model zoo's real-data tables at convergence (docs/real_data.md, README "Model zoo").
#
#   search   the learning rate of each trained model, chosen on VALIDATION only: ETH/UCY with univ held
#            out (the smallest training set: the other four scenes' train/ files; validation on their
#            val/ files), seed 0, lr ∈ {1e-3, 2e-3, 4e-3}. The choice is the lowest `val_score` (the
#            early-stopping metric at the tested checkpoint) in runs/zoo/search/results.csv; the test
#            metrics that the sweep also prints are not looked at for it.
#   ethucy   every model (± the plug-in) on the five leave-one-scene-out splits, seeds 0-2 (0-4 for the
#            plug-in pairs), each at its chosen learning rate (LR_<CONFIG> below, default the configs'
#            2e-3 until the search has run)
#   apollo   the same on ApolloScape's file splits
#
# Budgets are the configs' own: at most 60 epochs, early stopping with patience 8 on the validation
# metric, learning rate halved after 2 epochs without a better one. Resumable (a finished run is
# skipped, an interrupted one continues from last.ckpt); one torch thread per run.
# Usage: scripts/zoo_tables.sh [search|ethucy|apollo] [DATA_DIR]   (DATA_DIR holds ethucy/ and apolloscape/)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:?usage: $0 search|ethucy|apollo [DATA_DIR]}
DATA=${2:-data}
export OMP_NUM_THREADS=1
TRAINED=(gru cslstm causaltraj_host causaltraj)
lr_of() {  # the chosen learning rate of a config (its plug-in twin shares its host's)
  local name=${1%_causal}
  local var="LR_${name^^}"
  echo "${!var:-0.002}"
}
case $PART in
  search)
    for cfg in "${TRAINED[@]}"; do
      causaltraj sweep --configs "configs/ethucy/$cfg.yaml" --seeds 0 \
        --axis model.init_args.optimizer.init_args.lr=0.001,0.002,0.004 \
        --metrics minADE_20 minFDE_20 minADE_1 --out runs/zoo/search \
        -- --data.root "$DATA/ethucy" --data.scene univ --data.window_stride 3
    done
    ;;
  ethucy)
    E=(--axis data.scene=eth,hotel,univ,zara1,zara2 --test-overrides=--data.window_stride=1
      --metrics minADE_20 minFDE_20 minADE_1 minFDE_1 --out runs/zoo/ethucy)
    causaltraj sweep --configs configs/ethucy/cv.yaml "${E[@]}" -- --data.root "$DATA/ethucy"
    for seeds in "0 1 2" "3 4"; do
      for cfg in gru gru_causal cslstm cslstm_causal causaltraj_host causaltraj; do
        # the plug-in pairs get seeds 3-4 as well (5 paired seeds), the rest 3 seeds
        [[ $seeds == "3 4" && $cfg != gru* && $cfg != cslstm* ]] && continue
        # shellcheck disable=SC2086
        causaltraj sweep --configs "configs/ethucy/$cfg.yaml" --seeds $seeds "${E[@]}" \
          --pairs causaltraj_host:causaltraj -- --data.root "$DATA/ethucy" --data.window_stride 3 \
          --model.init_args.optimizer.init_args.lr "$(lr_of "$cfg")"
      done
    done
    ;;
  apollo)
    APOLLO=(--data.root "$DATA/apolloscape/prediction_train"
      --data.predict_file "$DATA/apolloscape/prediction_test/prediction_test.txt")
    A=(--test-overrides=--data.window_stride=1 --metrics WSADE WSFDE ADEv ADEp ADEb FDEv FDEp FDEb
      --out runs/zoo/apolloscape)
    causaltraj sweep --configs configs/apolloscape/cv.yaml "${A[@]}" -- "${APOLLO[@]}"
    for seeds in "0 1 2" "3 4"; do
      for cfg in gru gru_causal cslstm cslstm_causal causaltraj_host causaltraj; do
        [[ $seeds == "3 4" && $cfg != gru* && $cfg != cslstm* ]] && continue
        # shellcheck disable=SC2086
        causaltraj sweep --configs "configs/apolloscape/$cfg.yaml" --seeds $seeds "${A[@]}" \
          --pairs causaltraj_host:causaltraj -- "${APOLLO[@]}" --data.window_stride 2 \
          --model.init_args.optimizer.init_args.lr "$(lr_of "$cfg")"
      done
    done
    ;;
  *)
    echo "usage: $0 search|ethucy|apollo [DATA_DIR] (got '$PART')" >&2
    exit 2
    ;;
esac
