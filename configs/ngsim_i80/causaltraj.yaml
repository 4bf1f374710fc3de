# the native CausalTraj model map-less (no roadway geometry for this data: map_features null, no
# backdoor strata) with the occupancy BEV, on the real I-80 subset (docs/data/ngsim.md; EMD-
# reconstructed car following, lanes 1-3, metres, 10 Hz).
# L0 = MSE of the scored mode (RMSE protocol); test/RMSE_1s ... RMSE_5s; maneuver_selection says which
# maneuver's trajectory is scored (predicted argmax as CS-LSTM, or ground_truth as BAT/HLTP). docs/highway.md.
#   causaltraj fit  --config configs/ngsim_i80/causaltraj.yaml
#   causaltraj test --config configs/ngsim_i80/causaltraj.yaml --ckpt_path runs/ngsim_i80/causaltraj/best.ckpt
seed_everything: 0
model:
  class_path: causaltraj.tasks.highway.HighwayTask
  init_args:
    model:
      class_path: causaltraj.models.CausalTraj
      init_args:
        future_steps: 25
        num_modes: 6
        dim: 48
        agent_features: 6
        map_features: null
        bev_channels: 1
        bev_counterfactual: none  # the occupancy raster holds the neighbours only: nothing of the target history to hide
        variant: E
        n_strata: 3
        sample_steps: 2
        strength: 0.2
        counterfactual: zero_history
        progressive_stages: 2
        stage: joint
        intention_weight: 0.5
    loss:
      class_path: causaltraj.tasks.TrajectoryLoss
      init_args: {l0: mse}
    maneuver_selection: predicted
    future_steps: 25
    optimizer:
      class_path: torch.optim.AdamW
      init_args: {lr: 0.002, weight_decay: 0.0001}
    lr_scheduler:
      class_path: torch.optim.lr_scheduler.StepLR
      init_args: {step_size: 4, gamma: 0.5}
data:
  class_path: causaltraj.data.highway_dataset.NgsimI80DataModule
  init_args:
    files: [data/ngsim/i80_emd_reconstructed_carfollowing/df.parquet]
    map_source: none
    with_bev: true
    history_steps: 16
    future_steps: 25
    batch_size: 128
trainer:
  max_epochs: 8
  accelerator: auto
  devices: 1
  gradient_clip_val: 5.0
  default_root_dir: runs/ngsim_i80/causaltraj  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: best
        monitor: val/RMSE_5s
        mode: min
        save_last: true
        enable_version_counter: false
