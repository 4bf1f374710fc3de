#!/usr/bin/env bash
# Why the native model lost on ETH/UCY (docs/real_data.md, "Why the native model lost"): the GRU and the
# native model's variants D (no causal parts) and E (full, as configs/ethucy/causaltraj.yaml) trained on
# one leave-one-scene-out split with a long budget
# (40 epochs, early stopping patience 8, learning rate halved after 2 epochs without a better
# val/minADE_20), then `causaltraj eval modes` on both splits and `causaltraj eval gradients`. Seed 0; resumable (a finished model is
# skipped). The native model is trained as its config builds it; pass the first version's decoder with
# NATIVE_EXTRA="--model.init_args.model.init_args.score_trajectories false" and another OUT.
# Usage: scripts/native_diagnosis.sh [DATA_DIR [SCENE [OUT]]]   (default: data/ethucy univ runs/diagnosis/ethucy_univ)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-data/ethucy}
SCENE=${2:-univ}
OUT=${3:-runs/diagnosis/ethucy_$SCENE}
export OMP_NUM_THREADS=1
read -r -a NATIVE_EXTRA <<< "${NATIVE_EXTRA:-}"
D=(--data.root "$DATA" --data.scene "$SCENE" --data.window_stride 3)
CB='[{"class_path": "lightning.pytorch.callbacks.EarlyStopping", "init_args": {"monitor": "val/minADE_20", "patience": 8}}]'
SCHED='{"class_path": "torch.optim.lr_scheduler.ReduceLROnPlateau", "init_args": {"factor": 0.5, "patience": 2}}'
LONG=(--seed_everything 0 --trainer.max_epochs 40 --trainer.callbacks "$CB" --model.init_args.lr_scheduler "$SCHED"
  --model.init_args.lr_monitor val/minADE_20 --trainer.enable_progress_bar false)
NATIVE_D=(--model.init_args.model.init_args.variant D "${NATIVE_EXTRA[@]}")
NATIVE_E=("${NATIVE_EXTRA[@]}")
for name in gru native_D native_E; do
  if [[ ! -f $OUT/$name/seed_0/checkpoints/best.ckpt || ! -f $OUT/$name/done ]]; then
    config=configs/ethucy/gru.yaml extra=()
    [[ $name == native_D ]] && config=configs/ethucy/causaltraj.yaml extra=("${NATIVE_D[@]}")
    [[ $name == native_E ]] && config=configs/ethucy/causaltraj.yaml extra=("${NATIVE_E[@]}")
    resume=()
    [[ -f $OUT/$name/seed_0/checkpoints/last.ckpt ]] && resume=(--ckpt_path last)
    causaltraj fit --config "$config" "${D[@]}" "${LONG[@]}" "${extra[@]}" \
      --trainer.default_root_dir "$OUT/$name" --run_name seed_0 "${resume[@]}"
    touch "$OUT/$name/done"
  fi
done
for split in val test; do
  # validation windows as in training (every 3rd), test on every window (the tables' rule)
  stride=3
  [[ $split == test ]] && stride=1
  S=(--data.root "$DATA" --data.scene "$SCENE" --data.window_stride "$stride")
  causaltraj eval modes --split "$split" --config configs/ethucy/gru.yaml --ckpt "$OUT/gru/seed_0/checkpoints/best.ckpt" \
    --name gru --out "$OUT/modes_gru_$split" -- "${S[@]}"
  causaltraj eval modes --split "$split" --config configs/ethucy/causaltraj.yaml \
    --ckpt "$OUT/native_D/seed_0/checkpoints/best.ckpt" --name native_D --out "$OUT/modes_native_D_$split" \
    -- "${S[@]}" "${NATIVE_D[@]}"
  causaltraj eval modes --split "$split" --config configs/ethucy/causaltraj.yaml \
    --ckpt "$OUT/native_E/seed_0/checkpoints/best.ckpt" --name native_E --out "$OUT/modes_native_E_$split" \
    -- "${S[@]}" "${NATIVE_E[@]}"
done
# which loss part reaches which module group (20 training batches, the training windows)
S=(--data.root "$DATA" --data.scene "$SCENE" --data.window_stride 3)
causaltraj eval gradients --config configs/ethucy/gru.yaml --ckpt "$OUT/gru/seed_0/checkpoints/best.ckpt" \
  --name gru --out "$OUT/gradients_gru" -- "${S[@]}"
causaltraj eval gradients --config configs/ethucy/causaltraj.yaml --ckpt "$OUT/native_D/seed_0/checkpoints/best.ckpt" \
  --name native_D --out "$OUT/gradients_native_D" -- "${S[@]}" "${NATIVE_D[@]}"
causaltraj eval gradients --config configs/ethucy/causaltraj.yaml --ckpt "$OUT/native_E/seed_0/checkpoints/best.ckpt" \
  --name native_E --out "$OUT/gradients_native_E" -- "${S[@]}" "${NATIVE_E[@]}"
