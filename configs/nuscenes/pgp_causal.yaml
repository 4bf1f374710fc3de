# The PGP of pgp.yaml wrapped in CausalWrapper on the nuScenes prediction challenge: diffusion backdoor
# over its lane-node encodings (3 strata, traversals shared), zero counterfactual on the target encoding
# (node encodings, traversals and z kept), subtraction on the per-traversal decoder context.
#   causaltraj fit     --config configs/nuscenes/pgp_causal.yaml --data.dataroot /data/sets/nuscenes
#   causaltraj test    --config configs/nuscenes/pgp_causal.yaml --data.dataroot /data/sets/nuscenes --ckpt_path runs/nuscenes/pgp_causal/best.ckpt
#   causaltraj predict --config configs/nuscenes/pgp_causal.yaml --data.dataroot /data/sets/nuscenes --ckpt_path runs/nuscenes/pgp_causal/best.ckpt
# Agent features x y vx vy ax ay heading_cos heading_sin yaw_rate (9); map point features
# x y tx ty is_stop_line is_crosswalk is_connector (7).
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host:
          class_path: causaltraj.baselines.pgp.PGP
          init_args:
            future_steps: 12
            num_modes: 10
            agent_features: 9
            map_features: 7
            num_samples: 200
            horizon: 15
            max_poses: 20
            aggregator_dim: 128
            aggregator_heads: 8
            bc_weight: 0.5
        backdoor:
          class_path: causaltraj.plugins.DiffusionBackdoor
          init_args: {token_dim: 32, num_steps: 100, sample_steps: 2, strength: 0.2, num_layers: 1}
        counterfactual: zeros
        n_strata: 3
        combine: context
    eval_modes: [1, 5, 10]
    optimizer:
      class_path: torch.optim.AdamW
      init_args: {lr: 0.001, weight_decay: 0.0001}
    lr_scheduler:
      class_path: torch.optim.lr_scheduler.StepLR
      init_args: {step_size: 10, gamma: 0.5}
data:
  class_path: causaltraj.data.nuscenes.NuScenesDataModule
  init_args:
    dataroot: /data/sets/nuscenes
    version: v1.0-trainval
    cache_dir: runs/nuscenes/cache
    train_split: train
    val_split: train_val
    test_split: val
    predict_split: val
    regions: null
    test_regions: null
    max_neighbours: 16
    max_polylines: 64
    with_bev: false
    batch_size: 64
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  gradient_clip_val: 10.0
  default_root_dir: runs/nuscenes/pgp_causal  # every run: a folder of its own in here (version_N or --run_name)
  log_every_n_steps: 20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: best
        monitor: val/minADE_5
        mode: min
        save_last: true
        enable_version_counter: false
    - class_path: causaltraj.eval.nuscenes_submission.NuScenesSubmissionWriter
      init_args:
        output_path: submission.json
