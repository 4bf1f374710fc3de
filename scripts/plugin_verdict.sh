#!/usr/bin/env bash
# The runs behind the plug-in verdict (docs/causal_plugin.md, "Verdict"; tables in docs/causal_testbed.md).
#
#   gru    every method of the causal testbed around the GRU host, on both planted-shortcut pairs
#   hosts  the screening set (one method per mechanism and option that the GRU grid left standing,
#          with the plain host and the first version as references) around CS-LSTM, PGP and the
#          native model's host; a backdoor method is skipped for a host without map tokens (CS-LSTM)
#
# Seeds 0-4, seed-major (every method gets seed s before any gets s + 1), resumable: a finished
# (host, pair, method, seed) is skipped, so rerun the same command after an interruption. One torch
# thread per process; the two pairs run side by side (one core each on a 2-core machine).
# Usage: scripts/plugin_verdict.sh [gru|hosts|all] [OUT]     (default: all runs/testbed)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:-all}
OUT=${2:-runs/testbed}
export OMP_NUM_THREADS=1
export CAUSALTRAJ_COMMIT=${CAUSALTRAJ_COMMIT:-$(git rev-parse HEAD 2>/dev/null || echo unknown)}
SEEDS=(0 1 2 3 4)
PAIRS=(map_confounded history_confounded)
GRU_METHODS=(erm plugin reweight group_dro augment oracle cause_oracle
  backdoor_only backdoor_strata backdoor_gaussian strata_gaussian two_step_strata
  counterfactual_context counterfactual_learned counterfactual_output counterfactual_hidden tde
  tde_mean_history both_output both_hidden both_tde both_strata_output both_strata_tde map_blind)
HOST_METHODS=(erm plugin cause_oracle backdoor_only backdoor_strata map_blind
  counterfactual_context counterfactual_output counterfactual_hidden tde both_output both_strata_output)

run_pairs() {  # run_pairs HOST METHOD...: both pairs in parallel, wait for both
  local host=$1; shift
  local pids=()
  for pair in "${PAIRS[@]}"; do
    causaltraj testbed run --pair "$pair" --host "$host" --seeds "${SEEDS[@]}" --out "$OUT" --methods "$@" &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
}

if [[ $PART == gru || $PART == all ]]; then
  run_pairs gru "${GRU_METHODS[@]}"
  causaltraj testbed report --out "$OUT"
fi
if [[ $PART == hosts || $PART == all ]]; then
  for host in cslstm pgp causaltraj; do
    run_pairs "$host" "${HOST_METHODS[@]}"
    causaltraj testbed report --out "$OUT" --host "$host"
  done
fi
