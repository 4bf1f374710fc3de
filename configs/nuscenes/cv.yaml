# Constant velocity (last-step velocity) on the nuScenes prediction challenge: no parameters.
#   causaltraj preprocess --dataset nuscenes --dataroot /data/sets/nuscenes --version v1.0-trainval --output runs/nuscenes/cache --workers 8
#   causaltraj test    --config configs/nuscenes/cv.yaml --data.dataroot /data/sets/nuscenes   # the challenge's val split
#   causaltraj predict --config configs/nuscenes/cv.yaml --data.dataroot /data/sets/nuscenes   # runs/nuscenes/cv/submission.json
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.baselines.ConstantVelocity
      init_args:
        future_steps: 12
    eval_modes: [1]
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
    max_neighbours: 16
    max_polylines: 64
    with_bev: false
    batch_size: 256
trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  default_root_dir: runs/nuscenes/cv  # every run: a folder of its own in here (version_N or --run_name)
  callbacks:
    - class_path: causaltraj.eval.nuscenes_submission.NuScenesSubmissionWriter
      init_args:
        output_path: submission.json
