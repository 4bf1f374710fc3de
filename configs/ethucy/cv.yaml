# Constant velocity (last-step velocity, one sample) on ETH/UCY, leave one scene out.
#   causaltraj test --config configs/ethucy/cv.yaml --data.scene eth     # eth | hotel | univ | zara1 | zara2
# One mode, so minADE_1 / minFDE_1 (minADE_20 needs 20 modes; it is dropped for this model).
seed_everything: 0
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.baselines.ConstantVelocity
      init_args:
        future_steps: 12
    eval_modes: [1]  # one mode: best-of-20 tables report its minADE_1 (k ≤ num_modes is reported)
data:
  class_path: causaltraj.data.ethucy.EthUcyDataModule
  init_args:
    root: data/ethucy
    scene: eth
    history_steps: 8
    future_steps: 12
    frame_step: 10
    window_stride: 1
    max_neighbours: null
    batch_size: 512
trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  default_root_dir: runs/ethucy/cv  # every run: a folder of its own in here (version_N or --run_name)
