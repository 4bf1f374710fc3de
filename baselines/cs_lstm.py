"""CS-LSTM (Deo & Trivedi, CVPR-W 2018, "Convolutional Social Pooling for Vehicle Trajectory Prediction").

Reimplemented from the paper's description (sizes as in the paper and its public code's defaults):

* an LSTM encoder (input embedding 32, hidden 64) over the target's and each neighbour's (x, y) history;
* **convolutional social pooling**: neighbour encodings are placed in a 13 × 3 grid around the target
  (3 lanes × 13 cells of 15 ft ≈ 4.57 m, ±90 ft longitudinally), then conv 3×3 (64) → conv 3×1 (16)
  → max-pool (2, 1) → 80 features; the target's own encoding passes a 32-d "dynamics" embedding;
* maneuver classifiers over the 112-d encoding: lateral (keep, left, right) and longitudinal
  (normal, brake [, accelerate]);
* an LSTM decoder (128) conditioned on the encoding and a one-hot maneuver pair emits a bivariate
  Gaussian per step. Every maneuver pair is decoded, so the K = 3 × L trajectories come with mode
  probabilities P(lat)·P(lon) — the argmax mode is CS-LSTM's "predicted maneuver" trajectory.

Training follows CS-LSTM: the trajectory of the *labelled* maneuver pair is supervised
(``TrajectoryLoss(mode_selection="maneuver")`` in the configs), the maneuver heads by cross-entropy.

Grid cells come from the batch's ``neighbour_grid`` (lane·13 + cell, as the highway readers provide)
or, where a dataset has no lanes of its own, from an equivalent occupancy grid around the target:
lane = round(y / lane_width) (left, same, right), cell = round(x / cell_length) + 6. Several
neighbours in one cell are summed (the original keeps one per cell by construction of its data).

The output scales are the Gaussian σx, σy (ρ is predicted but the task's NLL is per axis).
Host protocol: encode gives the target and neighbour encodings (grid cells in ``extras``); fuse is the
social pooling plus dynamics embedding (context 112-d); decode is the maneuver heads and decoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import Tensor, nn

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.plugins.host import SceneTokens

_ROWS, _LANES = 13, 3


class CSLSTM(nn.Module):
    """Args:
    future_steps: T_f.
    num_lateral, num_longitudinal: maneuver classes (3 × 2 as CS-LSTM; 3 × 3 as BAT/HLTP).
    encoder_size, decoder_size, input_embedding, dyn_embedding, soc_conv, conv_3x1: layer sizes.
    cell_length, lane_width: occupancy grid geometry in metres (15 ft cells, 12 ft lanes).
    input_scale: multiplies positions before the network (metres are large numbers).
    """

    def __init__(
        self,
        future_steps: int = 25,
        num_lateral: int = 3,
        num_longitudinal: int = 2,
        encoder_size: int = 64,
        decoder_size: int = 128,
        input_embedding: int = 32,
        dyn_embedding: int = 32,
        soc_conv: int = 64,
        conv_3x1: int = 16,
        cell_length: float = 4.572,
        lane_width: float = 3.66,
        input_scale: float = 0.1,
    ) -> None:
        super().__init__()
        self.future_steps, self.num_lateral, self.num_longitudinal = future_steps, num_lateral, num_longitudinal
        self.num_modes = num_lateral * num_longitudinal
        self.cell_length, self.lane_width, self.input_scale = cell_length, lane_width, input_scale
        self.ip_emb = nn.Linear(2, input_embedding)
        self.enc_lstm = nn.LSTM(input_embedding, encoder_size, batch_first=True)
        self.dyn_emb = nn.Linear(encoder_size, dyn_embedding)
        self.soc_conv = nn.Conv2d(encoder_size, soc_conv, 3)
        self.conv_3x1 = nn.Conv2d(soc_conv, conv_3x1, (3, 1))
        self.soc_maxpool = nn.MaxPool2d((2, 1), padding=(1, 0))
        soc_size = conv_3x1 * ((_ROWS - 4 + 2 - 2) // 2 + 1)  # rows after 3x3, 3x1 convs and the pool
        self.context_dim = soc_size + dyn_embedding
        self.op_lat = nn.Linear(self.context_dim, num_lateral)
        self.op_lon = nn.Linear(self.context_dim, num_longitudinal)
        self.dec_lstm = nn.LSTM(self.context_dim + num_lateral + num_longitudinal, decoder_size, batch_first=True)
        self.op = nn.Linear(decoder_size, 5)
        # every (lateral, longitudinal) pair, lateral-major: mode k = lat·L + lon
        lat = torch.arange(num_lateral).repeat_interleave(num_longitudinal)
        lon = torch.arange(num_longitudinal).repeat(num_lateral)
        self.register_buffer(
            "mode_code",
            torch.cat([F.one_hot(lat, num_lateral), F.one_hot(lon, num_longitudinal)], -1).float(),
            persistent=False,
        )
        self.register_buffer("mode_lat", lat, persistent=False)
        self.register_buffer("mode_lon", lon, persistent=False)

    def _encode_tracks(self, xy: Tensor, mask: Tensor) -> Tensor:
        lead = xy.shape[:-2]
        x = F.leaky_relu(self.ip_emb(xy * self.input_scale * mask.unsqueeze(-1)), 0.1)
        _, (h, _) = self.enc_lstm(x.reshape(-1, *x.shape[-2:]))
        return h[-1].reshape(*lead, -1)

    def grid_cells(self, batch: SceneBatch) -> Tensor:
        """``B × N_a`` long cell index lane·13 + row (−1 outside the grid or in the ego cell)."""
        if batch.neighbour_grid is not None:
            return batch.neighbour_grid.masked_fill(~batch.neighbour_mask, -1)
        last = batch.neighbour_history[:, :, -1, :2]
        lane = 1 - torch.round(last[..., 1] / self.lane_width).long()  # left lane (y > 0) first
        row = torch.round(last[..., 0] / self.cell_length).long() + _ROWS // 2
        inside = (lane >= 0) & (lane < _LANES) & (row >= 0) & (row < _ROWS) & batch.neighbour_history_mask[:, :, -1]
        inside &= ~((lane == 1) & (row == _ROWS // 2))  # the target's own cell
        return torch.where(inside & batch.neighbour_mask, lane * _ROWS + row, torch.full_like(lane, -1))

    # ---- host protocol
    def encode(self, batch: SceneBatch) -> SceneTokens:
        target = self._encode_tracks(batch.target_history[..., :2], batch.target_history_mask)
        nbrs = self._encode_tracks(batch.neighbour_history[..., :2], batch.neighbour_history_mask)
        return SceneTokens(
            target=target, neighbours=nbrs, neighbour_mask=batch.neighbour_mask, extras={"grid": self.grid_cells(batch)}
        )

    def fuse(self, tokens: SceneTokens) -> Tensor:
        b, _, d = tokens.neighbours.shape
        cells = tokens.extras["grid"]
        slot = torch.where(cells >= 0, cells, torch.full_like(cells, _ROWS * _LANES))  # spare slot for "none"
        social = tokens.neighbours.new_zeros(b, _ROWS * _LANES + 1, d)
        social.scatter_add_(1, slot.unsqueeze(-1).expand(-1, -1, d), tokens.neighbours)
        grid = rearrange(social[:, :-1], "b (lane row) d -> b d row lane", lane=_LANES, row=_ROWS)
        soc = F.leaky_relu(self.conv_3x1(F.leaky_relu(self.soc_conv(grid), 0.1)), 0.1)
        soc = self.soc_maxpool(soc).flatten(1)
        return torch.cat([soc, F.leaky_relu(self.dyn_emb(tokens.target), 0.1)], -1)

    def decode_hidden(self, context: Tensor, batch: SceneBatch, copies: int = 1) -> Tensor:
        """Per-step states of the decoder LSTM for every maneuver pair, ``B × K × T_f × decoder_size``
        from ``context`` ``B × context_dim`` (``copies``·B rows in and out; no noise is drawn).

        The decoder's input is the same at every step — the context and the maneuver pair's one-hot
        code — so on CPU its input projection is computed once, not per step as ``nn.LSTM`` would:
        the context's part once per sample, the code's once per maneuver pair. The recurrence then
        runs on ``dec_lstm``'s own weights (gate order i, f, g, o): checkpoints are unchanged and the
        states are ``dec_lstm``'s on the repeated input to float rounding (the training step 1.45×
        faster on ETH/UCY). On a GPU ``dec_lstm`` itself runs (cuDNN's fused kernel).
        """
        if context.shape[-1] != self.context_dim:
            raise ValueError(
                f"CSLSTM.decode_hidden: context has {context.shape[-1]} features, expected {self.context_dim}"
            )
        if context.is_cuda:
            return self._decode_hidden_repeated(context)
        lstm, c_dim = self.dec_lstm, self.context_dim
        w_ih, w_hh = lstm.weight_ih_l0, lstm.weight_hh_l0
        from_context = F.linear(context, w_ih[:, :c_dim])  # B × 4H
        from_code = F.linear(self.mode_code, w_ih[:, c_dim:], lstm.bias_ih_l0 + lstm.bias_hh_l0)  # K × 4H
        drive = from_context.unsqueeze(1) + from_code  # B × K × 4H, the same at every step
        h = c = drive.new_zeros(*drive.shape[:-1], lstm.hidden_size)
        states = []
        for _ in range(self.future_steps):  # the recurrence itself is sequential in time
            i, f, g, o = (drive + F.linear(h, w_hh)).chunk(4, -1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            states.append(h)
        return torch.stack(states, 2)

    def _decode_hidden_repeated(self, context: Tensor) -> Tensor:
        """:meth:`decode_hidden` as ``nn.LSTM`` on the input repeated over the steps (for a GPU)."""
        b, k, t = context.shape[0], self.num_modes, self.future_steps
        cond = torch.cat([context.unsqueeze(1).expand(-1, k, -1), self.mode_code.expand(b, -1, -1)], -1)
        out, _ = self.dec_lstm(cond.reshape(b * k, 1, -1).expand(-1, t, -1))
        return out.reshape(b, k, t, -1)

    def decode_readout(self, hidden: Tensor, context: Tensor, batch: SceneBatch) -> Prediction:
        """The output layer (CS-LSTM's ``op``) on decoder states; maneuver heads read ``context``."""
        lat_logits, lon_logits = self.op_lat(context), self.op_lon(context)
        out = self.op(hidden)
        traj = out[..., :2] / self.input_scale
        scales = torch.exp(out[..., 2:4].clamp(-6, 6)) / self.input_scale
        mode_logits = lat_logits.log_softmax(-1)[:, self.mode_lat] + lon_logits.log_softmax(-1)[:, self.mode_lon]
        return Prediction(
            trajectories=traj,
            mode_logits=mode_logits,
            scales=scales,
            lateral_logits=lat_logits,
            longitudinal_logits=lon_logits,
            mode_maneuvers=torch.stack([self.mode_lat, self.mode_lon], -1),
        )

    def decode(self, context: Tensor, batch: SceneBatch) -> Prediction:
        return self.decode_readout(self.decode_hidden(context, batch), context, batch)

    def forward(self, batch: SceneBatch) -> Prediction:
        return self.decode(self.fuse(self.encode(batch)), batch)
