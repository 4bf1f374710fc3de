# Multimodal GRU (20 modes, best-of-20) on ETH/UCY, leave one scene out; train on the other scenes'
# train/ files, select the checkpoint on their val/ files, test on the held-out scene.
#   causaltraj fit  --config configs/ethucy/gru.yaml --data.scene eth
#   causaltraj test --config configs/ethucy/gru.yaml --data.scene eth --ckpt_path runs/ethucy/gru/best.ckpt
# (add --trainer.default_root_dir / checkpoint dirpath per scene when training several scenes)
# Training: augmentation (rotation about the target, mirror), early stopping (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs).
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model: {class_path: causaltraj.baselines.GRUPredictor, init_args: {num_modes: 20, use_map: false}}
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
