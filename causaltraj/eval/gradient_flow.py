"""``causaltraj eval gradients``: which part of the loss reaches which part of a trained model.

A model whose mode scores stay uniform, or whose fusion stages learn nothing, shows it here: for
every module group of a checkpoint (the parameter names' first ``--depth`` module levels, a
wrapper's ``host.`` prefix dropped) and every named part of the loss
(:meth:`causaltraj.tasks.losses.TrajectoryLoss.contributions`: ``l0``, ``laplace``, ``mode_ce``,
``maneuver``, the auxiliary losses such as ``intention`` or ``backdoor``, each with its learned
weight), the gradient's L2 norm, averaged over training batches; the gradient of the whole loss
over the parameters' norm (``|∇| / |θ|``, how fast a step moves that group); and the cosine between
the gradients of the regression (``l0``) and the mode score (``mode_ce``) in that group (negative:
the two pull the shared parameters apart).

The model runs in training mode (training-only losses included) on the training split with its
augmentation — the batches the optimiser sees — but no step is taken and the weights are not
changed.

Example::

    causaltraj eval gradients --config configs/ethucy/causaltraj.yaml --ckpt runs/ethucy/causaltraj/best.ckpt \\
        --num-batches 20 --out runs/eval/gradients -- --data.root data/ethucy --data.scene univ
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import torch
from torch import Tensor, nn


def module_groups(model: nn.Module, depth: int = 2) -> dict[str, list[tuple[str, nn.Parameter]]]:
    """Trainable parameters by module group: the first ``depth`` levels of each parameter's module
    path (its name without the last component), after a leading ``host.``; parameters of the top
    module itself form the group ``(own)``. Groups in order of first appearance."""
    if depth < 1:
        raise ValueError(f"depth must be ≥ 1, got {depth}")
    groups: dict[str, list[tuple[str, nn.Parameter]]] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        path = name.split(".")[:-1]
        if path[:1] == ["host"]:
            path = path[1:]
        groups.setdefault(".".join(path[:depth]) or "(own)", []).append((name, p))
    return groups


def _norm(grads: Sequence[Tensor | None]) -> Tensor:
    present = [g.reshape(-1) for g in grads if g is not None]
    return torch.cat(present).norm() if present else torch.zeros(())


def gradient_flow(
    model: nn.Module, loss_fn: nn.Module, batches: Iterable, depth: int = 2
) -> dict[str, dict[str, float]]:
    """Per module group (see :func:`module_groups`): ``params`` (count), ``|θ|``, ``|∇ loss|``,
    ``|∇|/|θ|``, ``|∇ PART|`` for every part of ``loss_fn.contributions`` that reaches the model, and
    ``cos(l0, mode_ce)`` when both exist — norms and cosines averaged over ``batches``
    (``SceneBatch``es with a future). ``loss_fn`` is a :class:`TrajectoryLoss`."""
    groups = module_groups(model, depth)
    params = [p for members in groups.values() for _, p in members]
    if not params:
        raise ValueError("the model has no trainable parameters")
    slices, start = {}, 0
    for g, members in groups.items():
        slices[g] = slice(start, start + len(members))
        start += len(members)
    sums: dict[str, dict[str, float]] = {g: {} for g in groups}
    counts: dict[str, dict[str, int]] = {g: {} for g in groups}

    def add(group: str, key: str, value: float) -> None:
        sums[group][key] = sums[group].get(key, 0.0) + value
        counts[group][key] = counts[group].get(key, 0) + 1

    model.train()
    n = 0
    for batch in batches:
        if batch.future is None:
            raise ValueError("causaltraj eval gradients needs batches with a ground-truth future (a training split)")
        parts = loss_fn.contributions(model(batch), batch)
        parts.pop("weighting", None)  # the learned weights' own regulariser reaches no model parameter
        names = list(parts)
        per_part: dict[str, tuple[Tensor | None, ...]] = {}
        for i, name in enumerate(names):
            if not parts[name].requires_grad:
                continue
            per_part[name] = torch.autograd.grad(
                parts[name], params, retain_graph=i < len(names) - 1, allow_unused=True
            )
        for g, sl in slices.items():
            total: list[Tensor | None] = [None] * (sl.stop - sl.start)
            for name, grads in per_part.items():
                gs = grads[sl]
                if all(x is None for x in gs):
                    continue
                add(g, f"|∇ {name}|", float(_norm(gs)))
                total = [a if b is None else (b if a is None else a + b) for a, b in zip(total, gs)]
            add(g, "|∇ loss|", float(_norm(total)))
            if "l0" in per_part and "mode_ce" in per_part:
                a, b = per_part["l0"][sl], per_part["mode_ce"][sl]
                if any(x is not None for x in a) and any(x is not None for x in b):
                    flat_a = torch.cat(
                        [(x if x is not None else torch.zeros_like(p)).reshape(-1) for x, (_, p) in zip(a, groups[g])]
                    )
                    flat_b = torch.cat(
                        [(x if x is not None else torch.zeros_like(p)).reshape(-1) for x, (_, p) in zip(b, groups[g])]
                    )
                    denom = float(flat_a.norm() * flat_b.norm())
                    if denom > 0:
                        add(g, "cos(l0, mode_ce)", float(flat_a @ flat_b) / denom)
        n += 1
    if n == 0:
        raise ValueError("causaltraj eval gradients got no batches")
    out: dict[str, dict[str, float]] = {}
    for g, members in groups.items():
        theta = float(_norm([p.detach() for _, p in members]))
        row = {"params": float(sum(p.numel() for _, p in members)), "|θ|": theta}
        row.update({k: v / counts[g][k] for k, v in sums[g].items()})
        row["|∇|/|θ|"] = row.get("|∇ loss|", 0.0) / theta if theta > 0 else math.nan
        out[g] = row
    return out


def main(argv: Sequence[str]) -> int:
    from causaltraj.tool_args import checkpoint_models, checkpoint_tool_parser

    p = checkpoint_tool_parser("causaltraj eval gradients", __doc__, "table")
    p.add_argument("--num-batches", type=int, default=20, help="training batches to average over (default 20)")
    p.add_argument("--depth", type=int, default=2, help="module levels per group (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/eval/gradients"))
    p.add_argument("overrides", nargs="*", help="CLI overrides applied to every config, e.g. --data.root DIR")
    args, extra = p.parse_known_args(list(argv))
    models = checkpoint_models(p, args)
    if args.num_batches < 1:
        p.error(f"--num-batches must be ≥ 1, got {args.num_batches}")

    import itertools

    from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv
    from causaltraj.experiment.factory import build
    from causaltraj.io import load_task_weights

    texts, csv_rows, keys = [], [], ["model", "group"]
    for name, config, ckpt in models:
        exp = build(config, [*args.overrides, *extra], seed=args.seed)
        load_task_weights(exp.task, ckpt)
        exp.datamodule.setup("fit")
        loader = itertools.islice(exp.datamodule.train_dataloader(), args.num_batches)
        flow = gradient_flow(exp.task.model, exp.task.loss_fn, loader, args.depth)
        cols = _columns(flow)
        keys += [c for c in cols if c not in keys]
        head = ["group", *cols]
        rows = [[g, *[_cell(row.get(c)) for c in cols]] for g, row in flow.items()]
        texts.append(f"### {name}\n\n" + markdown_table(head, rows) + "\n\n" + summary_line(flow))
        csv_rows += [{"model": name, "group": g, **row} for g, row in flow.items()]
    text = (
        f"Gradient norms per module group, mean over {args.num_batches} training batches "
        "(loss parts with their learned weights):\n\n" + "\n\n".join(texts) + "\n"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "gradients.md", text)
    write_csv(args.out / "gradients.csv", keys, [[r.get(k) for k in keys] for r in csv_rows])
    print(text)
    return 0


def summary_line(flow: dict[str, dict[str, float]]) -> str:
    """One sentence over the groups: the cosine of ``l0`` and ``mode_ce`` over the groups both reach
    (median, range, how many are negative), and the ``|∇ mode_ce|`` of the mode score's own groups
    (those the cross-entropy reaches and the regression does not), added."""
    cos = sorted(row["cos(l0, mode_ce)"] for row in flow.values() if "cos(l0, mode_ce)" in row)
    own = sum(row["|∇ mode_ce|"] for row in flow.values() if "|∇ mode_ce|" in row and "|∇ l0|" not in row)
    if not cos:
        return "No group is reached by both the regression and the mode cross-entropy."
    m = len(cos)
    median = cos[m // 2] if m % 2 else (cos[m // 2 - 1] + cos[m // 2]) / 2
    negative = sum(c < 0 for c in cos)
    return (
        f"cos(l0, mode_ce) over the {m} groups both reach: median {median:+.2f}, range [{cos[0]:+.2f}, "
        f"{cos[-1]:+.2f}], negative in {negative} of {m}; |∇ mode_ce| of the mode score's own groups "
        f"(reached by it alone), added: {own:.3g}."
    )


def _columns(flow: dict[str, dict[str, float]]) -> list[str]:
    """Table columns: size, norms of the whole loss, one per loss part (first appearance), the cosine."""
    first = ["params", "|θ|", "|∇ loss|", "|∇|/|θ|"]
    parts = dict.fromkeys(k for row in flow.values() for k in row if k.startswith("|∇ ") and k not in first)
    last = ["cos(l0, mode_ce)"] if any("cos(l0, mode_ce)" in row for row in flow.values()) else []
    return [*first, *parts, *last]


def _cell(value: float | None) -> str:
    if value is None:
        return "–"
    if value == int(value) and abs(value) >= 1:
        return str(int(value))
    return f"{value:.3g}"
