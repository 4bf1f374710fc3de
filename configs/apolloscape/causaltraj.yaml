# The native CausalTraj model (variant E) map-less and BEV-less: progressive fusion, dual-scale fusion,
# the zero-history counterfactual; no backdoor (no map tokens to stratify).
#   causaltraj fit  --config configs/apolloscape/causaltraj.yaml            # resume a killed run: add --ckpt_path last
#   causaltraj test --config configs/apolloscape/causaltraj.yaml --ckpt_path runs/apolloscape/causaltraj/best.ckpt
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
        n_strata: 1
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
