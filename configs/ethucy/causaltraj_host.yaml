# The native CausalTraj model without causal inference (variant D), map-less and BEV-less.
#   causaltraj fit  --config configs/ethucy/causaltraj_host.yaml --data.scene eth            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/ethucy/causaltraj_host.yaml --data.scene eth --ckpt_path runs/ethucy/causaltraj_host/best.ckpt
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/minADE_20 (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs), best checkpoint kept. See docs/real_data.md for results.
# Width and output scale chosen on validation (univ held out; docs/real_data.md, "The fix"): the decoder
# works in metres (output_scale 1.0; 10 m units kept it above 1 m of training error for ten epochs).
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.models.CausalTraj
      init_args: {num_modes: 20, dim: 64, output_scale: 1.0, map_features: null, bev_channels: null, variant: D, n_strata: 1}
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
