"""``causaltraj eval modes``: does a multimodal model know which of its modes is right?

A model can have a good minADE_k (one of its k modes lands near the truth) and a bad minADE_1 (the
mode it ranks first is another one). These figures tell the two failures apart, per checkpoint, on
the validation (or test) split (for the second, :func:`causaltraj.tasks.refit_mode_scores` refits
the score head on the frozen model):

* ``minADE_1`` / ``minADE_K`` (m): the most probable mode's ADE, and the best mode's;
* ``top = best``: how often the most probable mode is the one closest to the truth;
* ``rank of top``: mean rank of the most probable mode among the modes sorted by ADE (0 = best,
  K − 1 = worst; a model that ranks at random scores (K − 1)/2);
* ``p(best)``: mean probability the model gives the best mode (1/K for uniform probabilities);
* ``entropy``: mean entropy of the mode probabilities over log K (1 = uniform, 0 = one mode);
* ``mode spread`` (m): mean distance of each mode's endpoint from the modes' mean endpoint — 0 when
  the modes have collapsed onto one trajectory;
* ``mean-mode ADE`` (m): the ADE averaged over all modes (how far the typical mode is);
* ``token spread`` (only for a :class:`causaltraj.CausalWrapper` whose host's context has a mode
  axis, ``B × K × D``, such as the native model): the mean standard deviation of the context tokens
  across modes over their standard deviation across scenes — near 0 when every mode gets nearly the
  same token, and the modes differ only by what the decoder makes of tiny differences.

Example::

    causaltraj eval modes --config configs/ethucy/gru.yaml --ckpt runs/ethucy/gru/best.ckpt \\
        --config configs/ethucy/causaltraj.yaml --ckpt runs/ethucy/causaltraj/best.ckpt \\
        --out runs/eval/modes -- --data.root data/ethucy --data.scene univ
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import torch
from torch import Tensor

#: the table's columns, in order
COLUMNS: tuple[str, ...] = (
    "minADE_1",
    "minADE_K",
    "top = best",
    "rank of top",
    "p(best)",
    "entropy",
    "mode spread",
    "mean-mode ADE",
)


def mode_statistics(trajectories: Tensor, probs: Tensor, future: Tensor, future_mask: Tensor) -> dict[str, Tensor]:
    """Per-sample figures of :data:`COLUMNS` (each ``B``) for ``trajectories`` ``B × K × T × 2`` (m),
    ``probs`` ``B × K``, ``future`` ``B × T × 2`` and ``future_mask`` ``B × T``. Samples without a
    valid future step are dropped (``B`` is then the number kept)."""
    from causaltraj.metrics.functional import ade_per_mode, last_valid_index

    keep = future_mask.any(-1)
    trajectories, probs, future, future_mask = trajectories[keep], probs[keep], future[keep], future_mask[keep]
    ade = ade_per_mode(trajectories, future, future_mask)  # B × K
    b, k = ade.shape
    rows = torch.arange(b, device=ade.device)
    top, best = probs.argmax(-1), ade.argmin(-1)
    rank = (ade < ade[rows, top].unsqueeze(-1)).sum(-1)  # modes strictly closer than the top one
    p = probs.clamp(min=1e-12)
    entropy = -(probs * p.log()).sum(-1) / math.log(k) if k > 1 else torch.zeros(b, device=ade.device)
    end = trajectories[rows, :, last_valid_index(future_mask)]  # B × K × 2, at the last valid step
    spread = (end - end.mean(1, keepdim=True)).norm(dim=-1).mean(-1)
    return {
        "minADE_1": ade[rows, top],
        "minADE_K": ade[rows, best],
        "top = best": (top == best).to(ade.dtype),
        "rank of top": rank.to(ade.dtype),
        "p(best)": probs[rows, best],
        "entropy": entropy,
        "mode spread": spread,
        "mean-mode ADE": ade.mean(-1),
    }


@torch.no_grad()
def mode_diagnostics(model: torch.nn.Module, batches: Iterable) -> dict[str, float]:
    """Means of :func:`mode_statistics` over every sample of ``batches`` (``SceneBatch``es with a
    future), with ``samples`` and ``modes``; ``model`` is run in eval mode."""
    model.eval()
    parts: dict[str, list[Tensor]] = {c: [] for c in COLUMNS}
    tokens: list[Tensor] = []
    modes = None
    for batch in batches:
        if batch.future is None or batch.future_mask is None:
            raise ValueError("causaltraj eval modes needs batches with a ground-truth future (a val or test split)")
        pred = model(batch)
        modes = pred.trajectories.shape[1]
        if hasattr(model, "contexts") and modes > 1:
            context = model.contexts(batch, with_counterfactual=False)[0]
            if context.dim() == 3:  # B × K × D: one token per mode
                tokens.append(context.double().cpu())
        for name, value in mode_statistics(pred.trajectories, pred.probs, batch.future, batch.future_mask).items():
            parts[name].append(value.double().cpu())
    if modes is None:
        raise ValueError("causaltraj eval modes got no batches")
    values = {c: torch.cat(v) for c, v in parts.items()}
    n = int(values["minADE_1"].numel())
    if n == 0:
        raise ValueError("causaltraj eval modes: no sample with a valid future step")
    out = {**{c: float(v.mean()) for c, v in values.items()}, "samples": n, "modes": modes}
    if tokens:
        across_modes = torch.cat([t.std(1).mean(-1) for t in tokens]).mean()  # per scene, then averaged
        across_scenes = torch.cat([t.mean(1) for t in tokens]).std(0).mean()
        out["token spread"] = float(across_modes / across_scenes.clamp(min=1e-12))
    return out


def main(argv: Sequence[str]) -> int:
    from causaltraj.tool_args import checkpoint_models, checkpoint_tool_parser

    p = checkpoint_tool_parser("causaltraj eval modes", __doc__, "row")
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument("--num-batches", type=int, default=None, help="at most this many batches (default: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/eval/modes"))
    p.add_argument("overrides", nargs="*", help="CLI overrides applied to every config, e.g. --data.root DIR")
    args, extra = p.parse_known_args(list(argv))
    models = checkpoint_models(p, args)

    import itertools

    from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv
    from causaltraj.experiment.factory import build
    from causaltraj.io import load_task_weights

    results = {}
    for name, config, ckpt in models:
        exp = build(config, [*args.overrides, *extra], seed=args.seed)
        load_task_weights(exp.task, ckpt)
        exp.datamodule.setup("validate" if args.split == "val" else "test")
        loader = exp.datamodule.val_dataloader() if args.split == "val" else exp.datamodule.test_dataloader()
        results[name] = mode_diagnostics(exp.task.model, itertools.islice(loader, args.num_batches))
    head = ["model", "modes", "samples", *COLUMNS, "token spread"]
    spread = {n: (f"{r['token spread']:.3f}" if "token spread" in r else "–") for n, r in results.items()}
    rows = [[n, r["modes"], r["samples"], *[f"{r[c]:.3f}" for c in COLUMNS], spread[n]] for n, r in results.items()]
    text = f"Mode diagnostics on the {args.split} split (m where a length):\n\n" + markdown_table(head, rows) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "modes.md", text)
    csv_rows = [
        [n, r["modes"], r["samples"], *[r[c] for c in COLUMNS], r.get("token spread")] for n, r in results.items()
    ]
    write_csv(args.out / "modes.csv", head, csv_rows)
    print(text)
    return 0
