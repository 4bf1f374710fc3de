#!/usr/bin/env bash
# The native model's fix (docs/real_data.md, "The fix: the decoder's output scale"), on ETH/UCY with univ
# held out, seed 0, validation only for every choice.
#
#   early  4-epoch fits of each candidate change (40 s each here): training minADE_20 (`train/l0`) and
#          val/minADE_20 per epoch, printed one line per candidate. The GRU falls from 1.42 to 0.55 m in
#          four epochs; the native model as it was stays above 1 m and rises again — the screen asks
#          which change removes that.
#   full   the candidates worth a full run: the configs' budget (at most 60 epochs, early stopping
#          patience 8, learning rate halved after 2 epochs without a better val/minADE_20), one sweep
#          folder per change under OUT (default runs/zoo/native_fix), `causaltraj sweep` (resumable).
#
# The learning rates are those of the first search (native D 2e-3, E 4e-3), and every setting the
# configs have since changed (dim, output_scale) is given on the command line as it was for each run;
# the search of the fixed model is scripts/zoo_tables.sh search.
#   init   the untrained models' first predictions: endpoint distance and Laplace scale (m).
# Usage: scripts/native_fix.sh early|init|full [DATA_DIR [OUT]]     (DATA_DIR holds ethucy/)
set -euo pipefail
cd "$(dirname "$0")/.."
PART=${1:?usage: $0 early|init|full [DATA_DIR [OUT]]}
DATA=${2:-data}
OUT=${3:-runs/zoo/native_fix}
export OMP_NUM_THREADS=1
SPLIT=(--data.root "$DATA/ethucy" --data.scene univ --data.window_stride 3)
M=--model.init_args.model.init_args
K=model.init_args.model.init_args  # the same key as a sweep axis (no leading dashes)
LR=--model.init_args.optimizer.init_args.lr
early() {  # early NAME CONFIG OVERRIDES...: a 4-epoch fit, then its per-epoch curves
  local name=$1 config=$2; shift 2
  local dir=$OUT/early/$name
  if [[ ! -f $dir/done ]]; then
    rm -rf "$dir"
    causaltraj fit --config "configs/ethucy/$config.yaml" "${SPLIT[@]}" --trainer.max_epochs 4 \
      --trainer.enable_progress_bar false --trainer.default_root_dir "$OUT/early" --run_name "$name" \
      --seed_everything 0 "$@" > "$OUT/early/$name.log" 2>&1
    touch "$dir/done"
  fi
  python - "$name" "$dir" <<'EOF'
import csv, glob, sys
name, folder = sys.argv[1:]
rows = list(csv.DictReader(open(glob.glob(f"{folder}/**/metrics.csv", recursive=True)[0])))
l0 = " ".join(f"{float(r['train/l0_epoch']):.3f}" for r in rows if r.get("train/l0_epoch"))
val = " ".join(f"{float(r['val/minADE_20']):.3f}" for r in rows if r.get("val/minADE_20"))
print(f"| {name} | {l0} | {val} |")
EOF
}
case $PART in
  early)
    mkdir -p "$OUT/early"
    echo "| candidate | train minADE_20 (l0), epochs 0-3 | val minADE_20, epochs 0-3 |"
    echo "|---|---|---|"
    early gru gru $LR 0.004
    early D causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0
    early D_no_intention causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0 $M.intention_weight 0
    early D_token_scores causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0 $M.score_trajectories false
    early D_no_nll causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0 \
      --model.init_args.loss '{"class_path": "causaltraj.tasks.TrajectoryLoss", "init_args": {"nll": false}}'
    early D_batch_norm causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0 $M.context_norm batch
    early D_input_scale_1 causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 10.0 $M.input_scale 1.0
    early D_output_scale_1 causaltraj_host $LR 0.002 $M.dim 48 $M.output_scale 1.0
    early E causaltraj $LR 0.004 $M.dim 48 $M.output_scale 10.0 $M.combine context
    early E_output_scale_1 causaltraj $LR 0.004 $M.dim 48 $M.output_scale 1.0 $M.combine context
    early E_hidden_output_scale_1 causaltraj $LR 0.004 $M.dim 48 $M.output_scale 1.0 $M.combine hidden
    ;;
  init)
    # the untrained models' first predictions on 256 training windows of the same split (means over
    # windows and modes): how far the endpoints lie from the last observed position, how wide the scales are
    python - "$DATA/ethucy" <<'EOF'
import sys
import torch
from causaltraj.baselines import GRUPredictor
from causaltraj.data import EthUcyDataModule
from causaltraj.models import CausalTraj
dm = EthUcyDataModule(root=sys.argv[1], scene="univ", window_stride=20, max_neighbours=16, batch_size=256)
dm.setup("fit")
torch.manual_seed(0)  # the loader's shuffle
batch = next(iter(dm.train_dataloader()))
print(f"truth: endpoint {batch.future[:, -1].norm(dim=-1).mean():.2f} m from the last observed position")
native = dict(num_modes=20, dim=48, map_features=None, bev_channels=None, n_strata=1)
for name, build in [
    ("GRU", lambda: GRUPredictor(num_modes=20, use_map=False)),
    ("native D, output_scale 10", lambda: CausalTraj(variant="D", output_scale=10.0, **native)),
    ("native D, output_scale 1", lambda: CausalTraj(variant="D", output_scale=1.0, **native)),
]:
    torch.manual_seed(0)
    with torch.no_grad():
        pred = build().eval()(batch)
    end = pred.trajectories[:, :, -1].norm(dim=-1).mean()
    print(f"{name}: endpoints {end:.2f} m from the last observed position, Laplace scales {pred.scales.mean():.2f} m")
EOF
    ;;
  full)
    S=(--seeds 0 --metrics minADE_20 minFDE_20 minADE_1)
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis $K.dim=64,96 --out "$OUT/size" \
      -- "${SPLIT[@]}" $LR 0.002 $M.output_scale 10.0
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis $K.context_norm=layer \
      --out "$OUT/norm" -- "${SPLIT[@]}" $M.dim 48 $LR 0.002 $M.output_scale 10.0
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis trainer.gradient_clip_val=1.0 \
      --out "$OUT/clip" -- "${SPLIT[@]}" $M.dim 48 $LR 0.002 $M.output_scale 10.0
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis $K.mode_embeddings=true \
      --out "$OUT/mode_embeddings" -- "${SPLIT[@]}" $M.dim 48 $LR 0.002 $M.output_scale 10.0
    causaltraj sweep --configs configs/ethucy/causaltraj.yaml "${S[@]}" --axis $K.combine=hidden,tde \
      --out "$OUT/combine" -- "${SPLIT[@]}" $M.dim 48 $LR 0.004 $M.output_scale 10.0
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis $K.output_scale=1.0 \
      --out "$OUT/output_scale" -- "${SPLIT[@]}" $M.dim 48 $LR 0.002
    causaltraj sweep --configs configs/ethucy/causaltraj.yaml "${S[@]}" --axis $K.combine=hidden,context \
      --out "$OUT/output_scale_e" -- "${SPLIT[@]}" $M.dim 48 $LR 0.004 $M.output_scale 1.0
    # the size again, on the fixed model
    causaltraj sweep --configs configs/ethucy/causaltraj_host.yaml "${S[@]}" --axis $K.dim=64,96 \
      --out "$OUT/output_scale_size" -- "${SPLIT[@]}" $LR 0.002 $M.output_scale 1.0
    causaltraj sweep --configs configs/ethucy/causaltraj.yaml "${S[@]}" --axis $K.dim=64,96 \
      --out "$OUT/output_scale_size_e" -- "${SPLIT[@]}" $LR 0.004 $M.output_scale 1.0 $M.combine context
    ;;
  *)
    echo "usage: $0 early|init|full [DATA_DIR [OUT]] (got '$PART')" >&2
    exit 2
    ;;
esac
