# The first version of the plug-in (the settings of the earlier synthetic tables in docs/causal_plugin.md,
# docs/evaluation.md, docs/scaling.md, docs/pgp.md); the fragments in variants/gru_causal_v1/ apply on top of it.
# The GRU of gru.yaml wrapped in CausalWrapper: diffusion backdoor over its map tokens (3 strata),
# zero counterfactual on the target token, subtraction in context space.
#   causaltraj fit  --config configs/synthetic/gru_causal_v1.yaml
#   causaltraj test --config configs/synthetic/gru_causal_v1.yaml --ckpt_path runs/synthetic/gru_causal_v1/best.ckpt --data.test_split shifted
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.GRUPredictor}
        backdoor:
          class_path: causaltraj.plugins.DiffusionBackdoor
          init_args: {token_dim: 64, sample_steps: 2, num_layers: 1}
        n_strata: 3
        combine: context
    eval_modes: [1, 5]
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data: {class_path: causaltraj.data.SyntheticDataModule}
trainer: {max_epochs: 12}
