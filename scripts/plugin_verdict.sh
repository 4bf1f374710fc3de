#!/usr/bin/env bash
# The runs behind the plug-in verdict (docs/causal_plugin.md, "Verdict"; tables in docs/causal_testbed.md).
#
#   gru    every method of the causal testbed around the GRU host, on both planted-shortcut pairs
#   hosts  a screening set around the native model's host (both pairs), PGP and CS-LSTM (the
#          history pair only: PGP's lane graph and CS-LSTM read nothing of the zebra style, so the map
#          pair plants no shortcut in them — their do(A) effect is exactly 0): the plain host, the
#          first version, and the variants of each mechanism that the GRU grid left standing
#
# Seeds 0-4, seed-major (every method gets seed s before any gets s + 1), resumable: a finished
# (host, pair, method, seed) is skipped, so rerun the same command after an interruption. One torch
# thread per process; the two pairs run side by side (one core each on a 2-core machine).
# Usage: scripts/plugin_verdict.sh [gru|hosts|all] [OUT]     (default: all runs/testbed)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:-all}
OUT=${2:-runs/testbed}
if [[ $PART != gru && $PART != hosts && $PART != all ]]; then
  echo "usage: $0 [gru|hosts|all] [OUT] (got part '$PART')" >&2
  exit 2
fi
# background runs end with the script, however it ends (an error, Ctrl-C): a rerun never finds a
# half-finished twin still training the same cell
trap 'kill $(jobs -p) 2>/dev/null || true' EXIT INT TERM
export OMP_NUM_THREADS=1
SEEDS=(0 1 2 3 4)
PAIRS=(map_confounded history_confounded)
GRU_METHODS=(erm plugin reweight group_dro augment oracle cause_oracle
  backdoor_only backdoor_strata backdoor_gaussian strata_gaussian two_step_strata
  counterfactual_context counterfactual_learned counterfactual_output counterfactual_hidden tde
  tde_mean_history both_output both_hidden both_tde both_strata_output both_strata_tde map_blind)
HOST_METHODS=(erm plugin cause_oracle backdoor_strata counterfactual_output tde both_output both_strata_output)

run_pairs() {  # run_pairs HOST "PAIR..." METHOD...: the pairs in parallel, wait for all
  local host=$1 pairs=$2; shift 2
  local pids=()
  for pair in $pairs; do
    causaltraj testbed run --pair "$pair" --host "$host" --seeds "${SEEDS[@]}" --out "$OUT" --methods "$@" &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
}

if [[ $PART == gru || $PART == all ]]; then
  run_pairs gru "${PAIRS[*]}" "${GRU_METHODS[@]}"
  causaltraj testbed report --out "$OUT"
fi
if [[ $PART == hosts || $PART == all ]]; then
  # first the question the native host exists for (strata that replace the map tokens while its BEV
  # keeps the observed map), then the rest of the screening set
  run_pairs causaltraj "${PAIRS[*]}" erm backdoor_strata map_blind
  run_pairs causaltraj "${PAIRS[*]}" "${HOST_METHODS[@]}" map_blind
  causaltraj testbed report --out "$OUT" --host causaltraj
  # PGP and CS-LSTM side by side, one core each (a backdoor method is skipped for CS-LSTM: no map tokens)
  # both in the background (a foreground run would outlive the trap on Ctrl-C or kill)
  causaltraj testbed run --pair history_confounded --host pgp --seeds "${SEEDS[@]}" --out "$OUT" \
    --methods "${HOST_METHODS[@]}" &
  pgp=$!
  causaltraj testbed run --pair history_confounded --host cslstm --seeds "${SEEDS[@]}" --out "$OUT" \
    --methods "${HOST_METHODS[@]}" &
  cslstm=$!
  wait "$pgp"
  wait "$cslstm"
  causaltraj testbed report --out "$OUT" --host pgp
  causaltraj testbed report --out "$OUT" --host cslstm
fi
