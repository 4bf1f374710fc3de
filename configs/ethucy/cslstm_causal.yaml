# CS-LSTM of cslstm.yaml in CausalWrapper with its defaults for data without a map (zero counterfactual,
# total direct effect with α chosen on validation, α = 0 being CS-LSTM exactly; no map, so no backdoor).
# See docs/causal_plugin.md, "Verdict".
#   causaltraj fit  --config configs/ethucy/cslstm_causal.yaml --data.scene eth            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/ethucy/cslstm_causal.yaml --data.scene eth --ckpt_path runs/ethucy/cslstm_causal/best.ckpt
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/minADE_20 (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs), best checkpoint kept. See docs/real_data.md for results.
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host:
          class_path: causaltraj.baselines.CSLSTM
          init_args: {future_steps: 12, num_lateral: 1, num_longitudinal: 20}
        combine: tde
    eval_modes: [1, 20]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.ReduceLROnPlateau, init_args: {factor: 0.5, patience: 2}}
    lr_monitor: val/minADE_20
data:
  class_path: causaltraj.data.EthUcyDataModule
  init_args:
    max_neighbours: 16
    train_transforms:
      - {class_path: causaltraj.data.transforms.RandomRotation}
      - {class_path: causaltraj.data.transforms.RandomMirror}
trainer:
  max_epochs: 60
  callbacks: [{class_path: lightning.pytorch.callbacks.EarlyStopping, init_args: {monitor: val/minADE_20, patience: 8}}]
