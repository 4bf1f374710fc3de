# CS-LSTM wrapped in CausalWrapper: no map tokens, so the zero counterfactual combined as the total
# direct effect (α on validation; α = 0 is CS-LSTM exactly), on HighD (XX_tracks.csv + meta files, 25 Hz; put them in data/highD/data/).
# L0 = MSE of the scored mode (RMSE protocol); test/RMSE_1s ... RMSE_5s; maneuver_selection says which
# maneuver's trajectory is scored (predicted argmax as CS-LSTM, or ground_truth as BAT/HLTP). docs/highway.md.
#   causaltraj fit  --config configs/highd/cslstm_causal.yaml
#   causaltraj test --config configs/highd/cslstm_causal.yaml --ckpt_path runs/highd/cslstm_causal/best.ckpt
# or preprocess once (causaltraj preprocess --dataset highd --input ... --output runs/cache) and pass --data.cache <folder>.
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
  class_path: causaltraj.data.HighDDataModule
  init_args: {min_future_steps: 25, files: [data/highD/data], cache_root: runs/cache, map_source: none}
trainer: {max_epochs: 8}
