# The native host of causaltraj_host.yaml (variant D) with the plug-in's defaults for data without a
# map (no backdoor: it stratifies map tokens): the zero counterfactual on the target token,
# combined as the total direct effect, Y = Y_f − α·(Y_c − Ȳ_c) at inference with α chosen on
# validation at every validation epoch (α = 0 is native D exactly). Its gradient steps are native D's;
# the schedule, early stopping and checkpoint follow the calibrated validation score, so a fit is D's
# exactly while every calibration picks α = 0. It is the plug-in's
# default around the native host; native E (causaltraj.yaml) is the paper's own causal parts instead.
# See docs/causal_plugin.md, "Verdict".
#   causaltraj fit  --config configs/apolloscape/causaltraj_host_causal.yaml            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/apolloscape/causaltraj_host_causal.yaml --ckpt_path runs/apolloscape/causaltraj_host_causal/best.ckpt
# (`causaltraj sweep --tde-from causaltraj_host` evaluates it on trained native D weights instead.)
# Training: geometry-respecting augmentation (rotation about the target, mirror), early stopping on
# val/WSADE (patience 8; the learning rate halves after 2 epochs without a better one; at most 60 epochs), best checkpoint kept. See docs/real_data.md for results.
# Width and output scale as chosen on ETH/UCY validation (docs/real_data.md, "The fix").
model:
  class_path: causaltraj.tasks.apolloscape.ApolloScapeTask
  init_args:
    model:
      class_path: causaltraj.models.CausalTraj
      init_args:
        future_steps: 6
        num_modes: 1
        dim: 64
        output_scale: 1.0
        agent_features: 10
        map_features: null
        bev_channels: null
        # variant C's host is D's (no dual-scale fusion; no map, so no backdoor): C adds only the
        # counterfactual, here the plug-in's default (zeros on the target token, combined as TDE)
        variant: C
        n_strata: 1
        counterfactual: zeros
        combine: tde
    eval_modes: [1]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.ReduceLROnPlateau, init_args: {factor: 0.5, patience: 2}}
    lr_monitor: val/WSADE
data:
  class_path: causaltraj.data.ApolloScapeDataModule
  init_args:
    val_files: [result_9049_3_frame.txt, result_9055_10_frame.txt, result_9055_4_frame.txt,
                result_9055_8_frame.txt, result_9063_3_frame.txt]
    test_files: [result_9050_2_frame.txt, result_9050_4_frame.txt, result_9054_2_frame.txt,
                 result_9058_5_frame.txt, result_9059_8_frame.txt, result_9063_13_frame.txt]
    max_neighbours: 16
    train_transforms:
      - {class_path: causaltraj.data.transforms.RandomRotation, init_args: {max_degrees: 15.0}}
      - {class_path: causaltraj.data.transforms.RandomMirror}
trainer:
  max_epochs: 60
  callbacks:
    - {class_path: lightning.pytorch.callbacks.EarlyStopping, init_args: {monitor: val/WSADE, patience: 8}}
    - {class_path: causaltraj.eval.apolloscape_submission.ApolloScapeSubmissionWriter}
