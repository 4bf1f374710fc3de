# The GRU of gru.yaml on the nuScenes prediction challenge, in CausalWrapper with the plug-in's default (docs/causal_plugin.md, "Verdict"): no backdoor
# (no strata variant helped on both testbed pairs), the zero counterfactual on the target token
# combined as the total direct effect — trained as the plain host, Y = Y_f − α·(Y_c − Ȳ_c) at inference
# with α chosen on validation at every validation epoch (α = 0 is the host exactly).
#   causaltraj fit     --config configs/nuscenes/gru_causal.yaml --data.dataroot /data/sets/nuscenes
#   causaltraj test    --config configs/nuscenes/gru_causal.yaml --data.dataroot /data/sets/nuscenes --ckpt_path runs/nuscenes/gru_causal/best.ckpt
#   causaltraj predict --config configs/nuscenes/gru_causal.yaml --data.dataroot /data/sets/nuscenes --ckpt_path runs/nuscenes/gru_causal/best.ckpt
# Region generalisation: --data.regions [boston-seaport] --data.test_regions [singapore-onenorth,singapore-queenstown,singapore-hollandvillage]
# Agent features x y vx vy ax ay heading_cos heading_sin yaw_rate (9); map point features
# x y tx ty is_stop_line is_crosswalk is_connector (7).
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host:
          class_path: causaltraj.baselines.GRUPredictor
          init_args: {num_modes: 10, agent_features: 9, map_features: 7}
        combine: tde
    optimizer: {class_path: torch.optim.AdamW, init_args: {weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 10, gamma: 0.5}}
data:
  class_path: causaltraj.data.NuScenesDataModule
  init_args: {dataroot: /data/sets/nuscenes, max_neighbours: 16, max_polylines: 64}
trainer:
  max_epochs: 30
  gradient_clip_val: 10.0
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {filename: best, monitor: val/minADE_5, save_last: true, enable_version_counter: false}
    - {class_path: causaltraj.eval.nuscenes_submission.NuScenesSubmissionWriter}
