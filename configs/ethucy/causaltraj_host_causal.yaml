# The native host of causaltraj_host.yaml (variant D) with the plug-in's defaults for data without a
# map (no backdoor: it stratifies map tokens): the zero counterfactual on the target token,
# combined as the total direct effect, Y = Y_f − α·(Y_c − Ȳ_c) at inference with α chosen on
# validation at every validation epoch (α = 0 is native D exactly). Its gradient steps are native D's;
# the schedule, early stopping and checkpoint follow the calibrated validation score, so a fit is D's
# exactly while every calibration picks α = 0. It is the plug-in's
# default around the native host; native E (causaltraj.yaml) is the paper's own causal parts instead.
# See docs/causal_plugin.md, "Verdict".
#   causaltraj fit  --config configs/ethucy/causaltraj_host_causal.yaml --data.scene eth            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/ethucy/causaltraj_host_causal.yaml --data.scene eth --ckpt_path runs/ethucy/causaltraj_host_causal/best.ckpt
# (`causaltraj sweep --tde-from causaltraj_host` evaluates it on trained native D weights instead.)
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/minADE_20 (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs), best checkpoint kept. See docs/real_data.md for results.
# Width and output scale chosen on validation (univ held out; docs/real_data.md, "The fix"): the decoder
# works in metres (output_scale 1.0; 10 m units kept it above 1 m of training error for ten epochs).
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      # variant C's host is D's (no dual-scale fusion; no map, so no backdoor): C adds only the
      # counterfactual, here the plug-in's default (zeros on the target token, combined as TDE)
      class_path: causaltraj.models.CausalTraj
      init_args:
        {num_modes: 20, dim: 64, output_scale: 1.0, map_features: null, bev_channels: null, variant: C, n_strata: 1,
         counterfactual: zeros, combine: tde}
    eval_modes: [1, 20]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.ReduceLROnPlateau, init_args: {factor: 0.5, patience: 2}}
    lr_monitor: val/minADE_20
data:
  class_path: causaltraj.data.EthUcyDataModule
  init_args:
    max_neighbours: 16
    train_transforms:
      - {class_path: causaltraj.data.transforms.RandomRotation}
      - {class_path: causaltraj.data.transforms.RandomMirror}
trainer:
  max_epochs: 60
  callbacks: [{class_path: lightning.pytorch.callbacks.EarlyStopping, init_args: {monitor: val/minADE_20, patience: 8}}]
