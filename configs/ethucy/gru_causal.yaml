# The GRU of gru.yaml in CausalWrapper with its defaults for data without a map (no backdoor: it
# stratifies map tokens): the zero counterfactual on the target token, combined as the total direct
# effect — trained as the plain GRU, Y = Y_f − α·(Y_c − Ȳ_c) at inference with α chosen on validation
# at every validation epoch (α = 0 is the GRU exactly). See docs/causal_plugin.md, "Verdict".
#   causaltraj fit  --config configs/ethucy/gru_causal.yaml --data.scene eth            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/ethucy/gru_causal.yaml --data.scene eth --ckpt_path runs/ethucy/gru_causal/best.ckpt
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/minADE_20 (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs), best checkpoint kept. See docs/real_data.md for results.
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.GRUPredictor, init_args: {num_modes: 20, use_map: false}}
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
