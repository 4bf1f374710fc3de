# The first version of the plug-in (the settings of the earlier synthetic tables in docs/causal_plugin.md,
# docs/evaluation.md, docs/scaling.md: a learned combination of the two passes).
# CS-LSTM of cslstm.yaml wrapped in CausalWrapper. CS-LSTM encodes no map, so there is nothing for the
# diffusion backdoor to stratify: the wrapper applies the zero counterfactual with a learned combination.
#   causaltraj fit  --config configs/synthetic/cslstm_causal_v1.yaml
#   causaltraj test --config configs/synthetic/cslstm_causal_v1.yaml --ckpt_path runs/synthetic/cslstm_causal_v1/best.ckpt --data.test_split shifted
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.CSLSTM, init_args: {future_steps: 12, num_longitudinal: 3}}
        combine: learned
    loss: {class_path: causaltraj.tasks.TrajectoryLoss, init_args: {mode_selection: maneuver}}
    eval_modes: [1, 5]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data: {class_path: causaltraj.data.SyntheticDataModule, init_args: {with_map: false}}
trainer: {max_epochs: 12}
