# The first version of the plug-in (the settings of the earlier synthetic tables in docs/causal_plugin.md,
# docs/evaluation.md, docs/scaling.md, docs/pgp.md); the fragments in variants/pgp_causal_v1/ apply on top of it.
# The PGP of pgp.yaml wrapped in CausalWrapper: diffusion backdoor over its lane-node encodings (3 strata;
# the traversals are sampled once from the factual policy and shared), zero counterfactual on the target
# encoding (node encodings, traversals and z kept), subtraction on the per-traversal decoder context.
#   causaltraj fit  --config configs/synthetic/pgp_causal_v1.yaml
#   causaltraj test --config configs/synthetic/pgp_causal_v1.yaml --ckpt_path runs/synthetic/pgp_causal_v1/best.ckpt --data.test_split shifted
model:
  class_path: causaltraj.tasks.TrajectoryTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args:
        host: {class_path: causaltraj.baselines.pgp.PGP, init_args: {num_samples: 100, horizon: 8}}
        backdoor:
          class_path: causaltraj.plugins.DiffusionBackdoor
          init_args: {token_dim: 32, sample_steps: 2, num_layers: 1}
        n_strata: 3
        combine: context
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data: {class_path: causaltraj.data.SyntheticDataModule}
trainer:
  max_epochs: 12
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {filename: best, monitor: val/minADE_5, save_last: true, enable_version_counter: false}
