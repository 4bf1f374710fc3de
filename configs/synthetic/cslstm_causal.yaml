# CS-LSTM of cslstm.yaml wrapped in CausalWrapper. CS-LSTM encodes no map, so there is nothing for the
# diffusion backdoor to stratify: the wrapper applies the zero counterfactual with a learned combination.
#   causaltraj fit  --config configs/synthetic/cslstm_causal.yaml
#   causaltraj test --config configs/synthetic/cslstm_causal.yaml --ckpt_path runs/synthetic/cslstm_causal/best.ckpt --data.test_split shifted
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host:
          class_path: causaltraj.baselines.CSLSTM
          init_args:
            future_steps: 12
            num_lateral: 3
            num_longitudinal: 3
        backdoor: null  # CS-LSTM has no map tokens to stratify: counterfactual analysis only
        counterfactual: zeros
        n_strata: 1
        # learned, not subtract: CS-LSTM's context is [social pooling, target dynamics]; the zero
        # counterfactual changes only the target, so Ỹ − Ỹ_c would cancel the social part exactly
        combine: learned
    loss:
      class_path: causaltraj.tasks.TrajectoryLoss
      init_args: {mode_selection: maneuver}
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
    with_map: false
    batch_size: 64
trainer:
  max_epochs: 12
  accelerator: auto
  devices: 1
  gradient_clip_val: 5.0
  default_root_dir: runs/synthetic/cslstm_causal  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: best
        monitor: val/minADE_5
        mode: min
        save_last: true
        enable_version_counter: false
