# The GRU of gru.yaml, its mode-score head refit on the trained weights with everything else
# frozen: 5 epochs of cross-entropy towards the best mode (Adam, lr 1e-3), keeping the epoch of
# lowest validation minADE_1 (epoch 0 = the head as trained). Not trained itself (fit refuses it):
#   causaltraj sweep --configs configs/synthetic/gru.yaml --out runs/sweep
#   causaltraj sweep --configs configs/synthetic/gru_rescored.yaml --rescore-from gru --out runs/sweep
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model: {class_path: causaltraj.baselines.GRUPredictor, init_args: {num_modes: 6, hidden_dim: 64}}
    eval_modes: [1, 5]
    mode_score_refit_epochs: 5
    mode_score_refit_lr: 0.001
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data: {class_path: causaltraj.data.SyntheticDataModule}
trainer:
  max_epochs: 12
  callbacks:  # the CLI's default checkpoint follows the model (val/minADE_3 for a 3-mode GRU); this one stays on k = 5
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {filename: best, monitor: val/minADE_5, save_last: true, enable_version_counter: false}
