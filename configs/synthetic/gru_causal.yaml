# The GRU of gru.yaml in CausalWrapper with the plug-in's default (docs/causal_plugin.md, "Verdict"): no backdoor
# (no strata variant helped on both testbed pairs), the zero counterfactual on the target token
# combined as the total direct effect — trained as the plain host, Y = Y_f − α·(Y_c − Ȳ_c) at inference
# with α chosen on validation at every validation epoch (α = 0 is the host exactly).
#   causaltraj fit  --config configs/synthetic/gru_causal.yaml
#   causaltraj test --config configs/synthetic/gru_causal.yaml --ckpt_path runs/synthetic/gru_causal/best.ckpt --data.test_split shifted
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.GRUPredictor}
        combine: tde
    eval_modes: [1, 5]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data: {class_path: causaltraj.data.SyntheticDataModule}
trainer: {max_epochs: 12}
