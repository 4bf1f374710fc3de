#!/usr/bin/env bash
# Run records that outlive a machine: the tables in docs/real_data.md are made from the runs'
# `result.json` files, which live beside their checkpoints under runs/ (ignored by git, gone with the
# machine). This script copies the records, and nothing else, into a tracked folder and back.
#
#   keep     every RUNS/**/result.json → RECORDS/**/result.json, with the run's logged metrics
#            (logs/version_N/metrics.csv → curves/version_N.csv: the training curve, continued in a
#            new version by each resume, and the test's own version), and each sweep folder's
#            summary.md. Existing copies are replaced only by a newer source.
#   restore  every RECORDS/**/result.json that RUNS lacks → RUNS (never overwrites). A restored run
#            counts as finished: `causaltraj sweep` skips it, `causaltraj zoo` and
#            `python -m causaltraj.eval.grid_choice` read it; only a `--tde-from` or `--rescore-from`
#            evaluation, which needs the host run's checkpoint, must train the host again.
#
# Usage: scripts/records.sh keep|restore [RUNS [RECORDS]]   (defaults runs/zoo and records/zoo)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:?usage: $0 keep|restore [RUNS [RECORDS]]}
RUNS=${2:-runs/zoo}
RECORDS=${3:-records/zoo}
case $PART in
  keep)
    [[ -d $RUNS ]] || { echo "$0: no run folder $RUNS" >&2; exit 1; }
    n=0
    while IFS= read -r -d '' result; do
      run=$(dirname "$result")
      dest="$RECORDS/${run#"$RUNS"/}"
      mkdir -p "$dest"
      cp -u "$result" "$dest/result.json"
      # every logger version: a resumed fit continues in a new one, and the test logs its own
      for curve in "$run"/logs/version_*/metrics.csv; do
        [[ -f $curve ]] || continue
        mkdir -p "$dest/curves"
        cp -u "$curve" "$dest/curves/$(basename "$(dirname "$curve")").csv"
      done
      n=$((n + 1))
    done < <(find "$RUNS" -name result.json -print0)
    while IFS= read -r -d '' summary; do
      dest="$RECORDS/${summary#"$RUNS"/}"
      mkdir -p "$(dirname "$dest")"
      cp -u "$summary" "$dest"
    done < <(find "$RUNS" -name summary.md -print0)
    echo "kept $n run records from $RUNS in $RECORDS"
    ;;
  restore)
    [[ -d $RECORDS ]] || { echo "$0: no record folder $RECORDS" >&2; exit 1; }
    n=0
    while IFS= read -r -d '' result; do
      dest="$RUNS/${result#"$RECORDS"/}"
      if [[ ! -e $dest ]]; then
        mkdir -p "$(dirname "$dest")"
        cp "$result" "$dest"
        n=$((n + 1))
      fi
    done < <(find "$RECORDS" -name result.json -print0)
    echo "restored $n run records from $RECORDS to $RUNS"
    ;;
  *)
    echo "usage: $0 keep|restore [RUNS [RECORDS]] (got '$PART')" >&2
    exit 2
    ;;
esac
