# The native CausalTraj model (paper, all components; variant E) on the synthetic benchmark, trained in
# one stage (joint). Two-step strategy of the paper, from the same config (README, "The native model"):
#   step 1: causaltraj fit --config configs/synthetic/causaltraj.yaml --model.init_args.model.init_args.stage=backdoor \
#             --run_name step1
#   step 2: causaltraj fit --config configs/synthetic/causaltraj.yaml --model.init_args.model.init_args.stage=causal \
#             --model.init_args.init_weights=runs/synthetic/causaltraj/step1/checkpoints/best.ckpt
# Ablations: --model.init_args.model.init_args.variant A|B|C|D.
#   causaltraj fit  --config configs/synthetic/causaltraj.yaml
#   causaltraj test --config configs/synthetic/causaltraj.yaml --ckpt_path runs/synthetic/causaltraj/best.ckpt --data.test_split shifted
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.models.CausalTraj
      init_args:
        future_steps: 12
        num_modes: 6
        dim: 48
        agent_features: 6
        map_features: 8
        bev_channels: 3
        variant: E
        n_strata: 3
        sample_steps: 2
        strength: 0.2
        counterfactual: zero_history
        progressive_stages: 2
        stage: joint
        intention_weight: 0.5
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
    with_bev: true
    batch_size: 64
trainer:
  max_epochs: 12
  accelerator: auto
  devices: 1
  gradient_clip_val: 5.0
  default_root_dir: runs/synthetic/causaltraj  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: best
        monitor: val/minADE_5
        mode: min
        save_last: true
        enable_version_counter: false
