# The GRU of gru.yaml wrapped in CausalWrapper: diffusion backdoor over its map tokens (3 strata),
# zero counterfactual on the target token, subtraction in context space.
#   causaltraj fit  --config configs/synthetic/gru_causal.yaml
#   causaltraj test --config configs/synthetic/gru_causal.yaml --ckpt_path runs/synthetic/gru_causal/best.ckpt --data.test_split shifted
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
            num_modes: 6
            hidden_dim: 64
            agent_features: 6
            map_features: 8
            use_map: true
        backdoor:
          class_path: causaltraj.plugins.DiffusionBackdoor
          init_args: {token_dim: 64, num_steps: 100, sample_steps: 2, strength: 0.2, num_layers: 1}
        counterfactual: zeros
        n_strata: 3
        combine: context
    eval_modes: [1, 5]  # k ≤ num_modes (larger k would not be reported)
    optimizer:
      class_path: torch.optim.AdamW
      init_args: {lr: 0.002, weight_decay: 0.0001}
    lr_scheduler:
      class_path: torch.optim.lr_scheduler.StepLR
      init_args: {step_size: 4, gamma: 0.5}
data:
  class_path: causaltraj.data.SyntheticDataModule
  init_args:
    num_train: 8000
    num_val: 1000
    num_test: 2000
    test_split: iid
    seed: 0
    history_steps: 6
    future_steps: 12
    dt: 0.5
    with_map: true
    batch_size: 64
trainer:
  max_epochs: 12
  accelerator: auto
  devices: 1
  gradient_clip_val: 5.0
  default_root_dir: runs/synthetic/gru_causal  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: best
        monitor: val/minADE_5
        mode: min
        save_last: true
        enable_version_counter: false
