#!/usr/bin/env bash
# The model zoo's real-data tables at convergence (docs/real_data.md, README "Model zoo").
#
#   search   the learning rate of each trained model, chosen on VALIDATION only: ETH/UCY with univ held
#            out (the smallest training set: the other four scenes' train/ files; validation on their
#            val/ files), seed 0, lr ∈ {1e-3, 2e-3, 4e-3}. The choice is the lowest `val_score` (the
#            early-stopping metric at the tested checkpoint; `python -m causaltraj.eval.grid_choice
#            runs/zoo/search CONFIG` prints it); the test metrics that the sweep also prints are not
#            looked at. When the choice is an end of the grid, the grid is extended by halving (or
#            doubling) that end until the choice is interior or the bound 1.25e-4 / 1.6e-2 is reached.
#   search-apollo  the same on ApolloScape's validation sequences (runs/zoo/search_apollo; the
#            apollo tables use its choice)
#   ethucy   every model (± the plug-in) on the five leave-one-scene-out splits, seeds 0-2 (0-4 for the
#            plug-in pairs; the `*_causal` TDE wrappers are not trained again — a TDE wrapper trains
#            exactly as its host — but evaluated on their host run's weights with α chosen on
#            validation, `causaltraj sweep --tde-from`), each at its chosen learning rate
#            (LR_<CONFIG>, e.g. LR_GRU=0.001, overrides the search's choice; without either the run
#            stops and says so). Seed by seed: seed 0 of every model, then seed 1, …, so that an
#            unfinished table already compares every model on the same seeds. ZOO_CONFIGS="gru" (or
#            "causaltraj_host causaltraj", …) restricts it to those hosts and their twins, so that two
#            halves run side by side, one per core, never the same run twice. ZOO_SEEDS="0" (default
#            "0 1 2 3 4") stops a table after those seeds, e.g. to finish seed 0 before another part.
#   apollo   the same on ApolloScape's file splits
#   apollo-decay  the apollo table again, each model also at its chosen AdamW weight decay
#            (WD_<CONFIG>, e.g. WD_GRU=0.1, required for every host of the table: the choice of the
#            weight-decay grid on the validation files, docs/real_data.md), in runs/zoo/apolloscape_decay
#   ablation the native model's variants B and C on ETH/UCY univ, seeds 0-2 (D and E are in the tables)
#
# Budgets are the configs' own: at most 60 epochs, early stopping with patience 8 on the validation
# metric, learning rate halved after 2 epochs without a better one. Resumable (a finished run is
# skipped, an interrupted one continues from last.ckpt); one torch thread per run.
# Usage: scripts/zoo_tables.sh [search|search-apollo|ethucy|apollo|apollo-decay|ablation] [DATA_DIR]   (DATA_DIR holds ethucy/ and apolloscape/)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:?usage: $0 search|search-apollo|ethucy|apollo|apollo-decay|ablation [DATA_DIR]}
DATA=${2:-data}
export OMP_NUM_THREADS=1
# the trained configs the search covers; ZOO_CONFIGS="causaltraj_host" restricts it (two searches of
# different configs may run side by side, one per core)
read -r -a TRAINED <<< "${ZOO_CONFIGS:-gru cslstm causaltraj_host causaltraj}"
GRID=0.001,0.002,0.004  # the search's starting grid
lr_of() {  # lr_of SEARCH_DIR CONFIG: its chosen learning rate (a plug-in twin shares its host's)
  local name=${2%_causal}
  local var="LR_${name^^}"
  if [[ -n ${!var:-} ]]; then
    echo "${!var}"
  else
    python -m causaltraj.eval.grid_choice "$1" "$name" --final "$GRID" | cut -d' ' -f1
  fi
}
search() {  # search SEARCH_DIR CONFIG_DIR SWEEP_ARGS...: every trained config over the lr grid, extended at its ends
  local out=$1 dir=$2; shift 2
  for cfg in "${TRAINED[@]}"; do
    local grid=$GRID
    while [[ $grid != - ]]; do
      causaltraj sweep --configs "$dir/$cfg.yaml" --seeds 0 --axis "model.init_args.optimizer.init_args.lr=$grid" \
        --out "$out" "$@"
      grid=$(python -m causaltraj.eval.grid_choice "$out" "$cfg" | cut -d' ' -f2)
    done
  done
}
# the hosts a table covers, each with its plug-in twin (`gru` → gru, gru_causal); ZOO_CONFIGS="gru" or
# "causaltraj_host causaltraj" restricts a table too, so that two halves of it run side by side, one per
# core, without ever running the same run twice (constant velocity goes with the half that has gru)
read -r -a HOSTS <<< "${ZOO_CONFIGS:-gru causaltraj_host causaltraj cslstm}"
LEAVE_ONE_OUT=(--axis data.scene=eth,hotel,univ,zara1,zara2)
# the seeds a table runs (checked before any run starts)
read -r -a SEEDS <<< "${ZOO_SEEDS:-0 1 2 3 4}"
[[ ${#SEEDS[@]} -gt 0 ]] || { echo "ZOO_SEEDS is empty: give seeds 0-4, e.g. ZOO_SEEDS=\"0 1\"" >&2; exit 2; }
for seed in "${SEEDS[@]}"; do
  [[ $seed =~ ^[0-4]$ ]] || { echo "ZOO_SEEDS: seeds are 0-4, got '$seed'" >&2; exit 2; }
done
WEIGHT_DECAY=0  # set to 1 by the apollo-decay part only (never taken from the environment)
decay_of() {  # decay_of CONFIG: the override of its chosen weight decay (WD_<CONFIG>) when the table uses one
  [[ ${WEIGHT_DECAY:-0} == 1 ]] || return 0
  local name=${1%_causal}
  local var="WD_${name^^}"
  [[ -n ${!var:-} ]] || { echo "$PART: give $var, the weight decay chosen on validation for $name" >&2; exit 2; }
  echo "--model.init_args.optimizer.init_args.weight_decay=${!var}"
}
table() {  # table OUT SEARCH_DIR CONFIG_DIR SWEEP_ARGS... -- DATA_ARGS...: a converged table, seed by seed
  local out=$1 searched=$2 dir=$3; shift 3
  local sweep_args=() data_args=()
  while [[ $# -gt 0 && $1 != -- ]]; do sweep_args+=("$1"); shift; done
  [[ $# -gt 0 ]] && shift
  data_args=("$@")
  local common=(--test-overrides=--data.window_stride=1 --out "$out" --pairs causaltraj_host:causaltraj)
  if [[ " ${HOSTS[*]} " == *" gru "* ]]; then
    causaltraj sweep --configs "$dir/cv.yaml" "${sweep_args[@]}" "${common[@]}" -- "${data_args[@]}"
  fi
  # seed-major: after each seed every model has a full row, so an unfinished table still compares them;
  # the plug-in pairs get seeds 3-4 as well (5 paired seeds), the rest 3 seeds
  for seed in "${SEEDS[@]}"; do
    for host in "${HOSTS[@]}"; do
      [[ $seed -ge 3 && $host != gru && $host != cslstm ]] && continue
      local lr decay
      lr=$(lr_of "$searched" "$host")
      decay=$(decay_of "$host")
      causaltraj sweep --configs "$dir/$host.yaml" --seeds "$seed" "${sweep_args[@]}" "${common[@]}" \
        -- "${data_args[@]}" --data.window_stride "$STRIDE" --model.init_args.optimizer.init_args.lr "$lr" $decay
      # a TDE wrapper trains exactly as its host: evaluated on the host run's weights, α on validation
      if [[ -f $dir/${host}_causal.yaml ]]; then
        causaltraj sweep --configs "$dir/${host}_causal.yaml" --seeds "$seed" "${sweep_args[@]}" "${common[@]}" \
          --tde-from "$host" -- "${data_args[@]}" --data.window_stride "$STRIDE" \
          --model.init_args.optimizer.init_args.lr "$lr" $decay
      fi
    done
  done
}
case $PART in
  search)
    search runs/zoo/search configs/ethucy --metrics minADE_20 minFDE_20 minADE_1 \
      -- --data.root "$DATA/ethucy" --data.scene univ --data.window_stride 3
    ;;
  search-apollo)
    search runs/zoo/search_apollo configs/apolloscape --metrics WSADE WSFDE \
      -- --data.root "$DATA/apolloscape/prediction_train" --data.window_stride 2
    ;;
  ethucy)
    STRIDE=3 table runs/zoo/ethucy runs/zoo/search configs/ethucy "${LEAVE_ONE_OUT[@]}" \
      --metrics minADE_20 minFDE_20 minADE_1 minFDE_1 -- --data.root "$DATA/ethucy"
    ;;
  apollo)
    STRIDE=2 table runs/zoo/apolloscape runs/zoo/search_apollo configs/apolloscape \
      --metrics WSADE WSFDE ADEv ADEp ADEb FDEv FDEp FDEb -- --data.root "$DATA/apolloscape/prediction_train" \
      --data.predict_file "$DATA/apolloscape/prediction_test/prediction_test.txt"
    ;;
  apollo-decay)
    # every host's WD_<CONFIG> is checked before the first run starts
    for host in "${HOSTS[@]}"; do WEIGHT_DECAY=1 decay_of "$host" >/dev/null; done
    WEIGHT_DECAY=1 STRIDE=2 table runs/zoo/apolloscape_decay runs/zoo/search_apollo configs/apolloscape \
      --metrics WSADE WSFDE ADEv ADEp ADEb FDEv FDEp FDEb -- --data.root "$DATA/apolloscape/prediction_train" \
      --data.predict_file "$DATA/apolloscape/prediction_test/prediction_test.txt"
    ;;
  ablation)
    # the native model's components at convergence on one split (univ held out), seeds 0-2: B (one
    # progressive stage) and C (no dual-scale fusion); A is E here (no BEV on ETH/UCY), and D / E are the
    # tables' causaltraj_host / causaltraj runs of the same split and seeds (the same runs: same config,
    # overrides and seed)
    lr=$(lr_of runs/zoo/search causaltraj)
    causaltraj sweep --configs configs/ethucy/causaltraj.yaml --seeds 0 1 2 \
      --axis model.init_args.model.init_args.variant=B,C --test-overrides=--data.window_stride=1 \
      --metrics minADE_20 minFDE_20 minADE_1 minFDE_1 --out runs/zoo/ablation_ethucy \
      -- --data.root "$DATA/ethucy" --data.scene univ --data.window_stride 3 --model.init_args.optimizer.init_args.lr "$lr"
    ;;
  *)
    echo "usage: $0 search|search-apollo|ethucy|apollo|apollo-decay|ablation [DATA_DIR] (got '$PART')" >&2
    exit 2
    ;;
esac
