# CS-LSTM wrapped in CausalWrapper: no map tokens, so the zero counterfactual combined as the total
# direct effect (α on validation; α = 0 is CS-LSTM exactly), on the real I-80 subset (docs/data/ngsim.md; EMD-reconstructed car following, lanes
# 1-3, metres, 10 Hz).
# L0 = MSE of the scored mode (RMSE protocol); test/RMSE_1s ... RMSE_5s; maneuver_selection says which
# maneuver's trajectory is scored (predicted argmax as CS-LSTM, or ground_truth as BAT/HLTP). docs/highway.md.
#   causaltraj fit  --config configs/ngsim_i80/cslstm_causal.yaml
#   causaltraj test --config configs/ngsim_i80/cslstm_causal.yaml --ckpt_path runs/ngsim_i80/cslstm_causal/best.ckpt
model:
  class_path: causaltraj.tasks.highway.HighwayTask
  init_args:
    model:
      class_path: causaltraj.CausalWrapper
      init_args: {host: {class_path: causaltraj.baselines.CSLSTM}, combine: tde}
    loss: {class_path: causaltraj.tasks.TrajectoryLoss, init_args: {l0: mse, mode_selection: maneuver}}
    optimizer: {class_path: torch.optim.AdamW, init_args: {lr: 0.002, weight_decay: 0.0001}}
    lr_scheduler: {class_path: torch.optim.lr_scheduler.StepLR, init_args: {step_size: 4, gamma: 0.5}}
data:
  class_path: causaltraj.data.NgsimI80DataModule
  init_args: {files: [data/ngsim/i80_emd_reconstructed_carfollowing/df.parquet], map_source: none}
trainer: {max_epochs: 8}
