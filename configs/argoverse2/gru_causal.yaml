# The GRU of gru.yaml on Argoverse 2, in CausalWrapper with the plug-in's default (docs/causal_plugin.md, "Verdict"): no backdoor
# (no strata variant helped on both testbed pairs), the zero counterfactual on the target token
# combined as the total direct effect — trained as the plain host, Y = Y_f − α·(Y_c − Ȳ_c) at inference
# with α chosen on validation at every validation epoch (α = 0 is the host exactly).
#   causaltraj fit     --config configs/argoverse2/gru_causal.yaml --data.root data/argoverse2
#   causaltraj test    --config configs/argoverse2/gru_causal.yaml --data.root data/argoverse2 --ckpt_path runs/argoverse2/gru_causal/best.ckpt
#   causaltraj predict --config configs/argoverse2/gru_causal.yaml --data.root data/argoverse2 --ckpt_path runs/argoverse2/gru_causal/best.ckpt
# Agent features (8) and map point features (15) as in gru.yaml.
model:
  class_path: causaltraj.tasks.argoverse2.Argoverse2Task
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.GRUPredictor, init_args: {future_steps: 60, agent_features: 8, map_features: 15}}
        counterfactual: zeros
        combine: tde
    eval_modes: [1, 6]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.001, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 10, gamma: 0.5}}
data:
  class_path: causaltraj.data.Argoverse2DataModule
  init_args: {max_neighbours: 32, max_polylines: 128}
trainer:
  max_epochs: 30
  accelerator: auto
  gradient_clip_val: 10.0
  callbacks:
    - {class_path: causaltraj.eval.argoverse2_submission.Argoverse2SubmissionWriter, init_args: {output_path: submission.parquet}}
