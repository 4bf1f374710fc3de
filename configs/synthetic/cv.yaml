# Constant velocity on the synthetic benchmark: no parameters, so evaluate it directly.
#   causaltraj validate --config configs/synthetic/cv.yaml
#   causaltraj test     --config configs/synthetic/cv.yaml --data.test_split shifted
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
    batch_size: 256
trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  default_root_dir: runs/synthetic/cv  # every run: a folder of its own in here (version_N or --run_name)
