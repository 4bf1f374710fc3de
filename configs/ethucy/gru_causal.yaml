# The GRU of gru.yaml in CausalWrapper. No map here, so no backdoor (it stratifies map tokens):
# the zero counterfactual on the target token only, combined by a learned MLP (subtraction would cancel
# the target-independent social context).
#   causaltraj fit  --config configs/ethucy/gru_causal.yaml --data.scene eth            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/ethucy/gru_causal.yaml --data.scene eth --ckpt_path runs/ethucy/gru_causal/best.ckpt
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/minADE_20 (patience 3), best checkpoint kept. See docs/real_data.md for results.
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host:
          class_path: causaltraj.baselines.GRUPredictor
          init_args:
            future_steps: 12
            num_modes: 20
            hidden_dim: 64
            agent_features: 6
            use_map: false
        backdoor: null
        counterfactual: zeros
        n_strata: 1
        combine: learned
    eval_modes:
    - 1
    - 20
    optimizer:
      class_path: torch.optim.AdamW
      init_args:
        lr: 0.002
        weight_decay: 0.0001
    lr_scheduler:
      class_path: torch.optim.lr_scheduler.StepLR
      init_args:
        step_size: 4
        gamma: 0.5
data:
  class_path: causaltraj.data.ethucy.EthUcyDataModule
  init_args:
    root: data/ethucy
    scene: eth
    history_steps: 8
    future_steps: 12
    frame_step: 10
    window_stride: 1
    max_neighbours: 16
    batch_size: 128
    train_transforms:
    - class_path: causaltraj.data.transforms.RandomRotation
      init_args:
        max_degrees: 180.0
    - class_path: causaltraj.data.transforms.RandomMirror
      init_args:
        p: 0.5
trainer:
  max_epochs: 15
  accelerator: auto
  devices: 1
  gradient_clip_val: 5.0
  default_root_dir: runs/ethucy/gru_causal  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      filename: best
      monitor: val/minADE_20
      mode: min
      save_last: true
      enable_version_counter: false
  - class_path: lightning.pytorch.callbacks.EarlyStopping
    init_args:
      monitor: val/minADE_20
      mode: min
      patience: 3
