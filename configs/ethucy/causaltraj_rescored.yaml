# The full native model E of causaltraj.yaml, its mode-score head refit on the trained weights with
# everything else frozen: 20 epochs of cross-entropy towards the best mode (Adam, lr 1e-3), keeping
# the epoch of lowest validation minADE_1 (epoch 0 = the head as trained). The trajectories are the
# host's. Not trained itself: it reads the finished causaltraj runs of the same sweep folder.
#   causaltraj sweep --configs configs/ethucy/causaltraj.yaml --axis data.scene=eth --out runs/zoo/ethucy -- --data.root data/ethucy
#   causaltraj sweep --configs configs/ethucy/causaltraj_rescored.yaml --rescore-from causaltraj --axis data.scene=eth --out runs/zoo/ethucy -- --data.root data/ethucy
# See docs/real_data.md, "The native model's mode scores, refit".
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.models.CausalTraj
      init_args: {num_modes: 20, dim: 64, output_scale: 1.0, map_features: null, bev_channels: null, n_strata: 1}
    eval_modes: [1, 20]
    mode_score_refit_epochs: 20
    mode_score_refit_lr: 0.001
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
