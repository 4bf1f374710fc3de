"""``causaltraj eval sensitivity``: which inputs does a trained model use?

For each input group of the test data — the target history, all neighbours and each neighbour
type (and, with ``--nearest K ...``, the neighbours beyond each window's K nearest: a less crowded
scene), the map and each map attribute, the BEV — the mean displacement (m) of the predicted
trajectories when that group is removed or replaced by its counterfactual
(:mod:`causaltraj.data.batch_interventions`), for the most likely mode and over all modes, and how
the error of the most likely mode responds (``ade_change``, m: its ADE under the intervention minus
its ADE on the factual input; positive where the model needs the group). Several models are shown
side by side (for example a plain host and the same host wrapped)::

    causaltraj eval sensitivity --config configs/synthetic/gru.yaml --ckpt A.ckpt \\
        --config configs/synthetic/gru_causal.yaml --ckpt B.ckpt --out runs/sensitivity

Writes ``sensitivity.md`` and ``sensitivity.csv`` under ``--out`` (atomically).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

COLUMNS = ("best_mode", "all_modes", "ade_change")


def _weight(key: str, scored: int, size: int) -> int:
    """The samples an entry of :func:`input_sensitivity` averages over: an error entry (``ade_*``)
    the ``scored`` ones (with a future), a displacement all ``size`` of the batch."""
    return scored if key.startswith("ade_") else size


def sensitivity_of(
    task, datamodule, num_batches: int, seed: int, nearest: Sequence[int] = ()
) -> dict[str, dict[str, float]]:
    """Sample-weighted mean of :func:`~causaltraj.plugins.sensitivity.input_sensitivity` over the
    first ``num_batches`` test batches (its ADE entries weighted by the samples they score); each
    ``k`` of ``nearest`` adds the group ``neighbours beyond the nearest k``
    (:func:`~causaltraj.data.batch_interventions.keep_nearest_neighbours`)."""
    from causaltraj.data.batch_interventions import default_interventions, keep_nearest_neighbours
    from causaltraj.plugins.sensitivity import input_sensitivity

    datamodule.setup("test")
    totals: dict[str, dict[str, float]] = {}
    weights: dict[str, float] = {}  # per entry: the samples it averages (the ADE entries: the scored ones)
    for i, batch in enumerate(datamodule.test_dataloader()):
        if i >= num_batches:
            break
        groups = default_interventions(batch, getattr(datamodule, "map_features", None))
        for k in nearest:
            groups[f"neighbours beyond the nearest {k}"] = lambda b, k=k: keep_nearest_neighbours(b, k)
        result = input_sensitivity(task.model, batch, groups, seed=seed + i)
        scored = 0 if batch.future_mask is None else int(batch.future_mask.any(-1).sum())
        for name, values in result.items():
            acc = totals.setdefault(name, {})
            for k, v in values.items():
                acc[k] = acc.get(k, 0.0) + v * _weight(k, scored, batch.batch_size)
        for k in next(iter(result.values()), {}):
            weights[k] = weights.get(k, 0.0) + _weight(k, scored, batch.batch_size)
    if not weights:
        raise ValueError("the test split gave no batches: nothing to measure")
    return {name: {k: v / weights[k] for k, v in values.items()} for name, values in totals.items()}


def main(argv: Sequence[str]) -> int:
    from causaltraj.tool_args import checkpoint_models, checkpoint_tool_parser

    p = checkpoint_tool_parser("causaltraj eval sensitivity", __doc__)
    p.add_argument("--num-batches", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--nearest",
        type=int,
        nargs="*",
        default=[],
        metavar="K",
        help="also remove each window's neighbours beyond its K nearest (a less crowded scene), per K",
    )
    p.add_argument("--out", type=Path, default=Path("runs/sensitivity"))
    p.add_argument("overrides", nargs="*", help="CLI overrides applied to every config, e.g. --data.num_test=256")
    args, extra = p.parse_known_args(list(argv))
    models = checkpoint_models(p, args)
    names = [name for name, _, _ in models]

    from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv
    from causaltraj.experiment.factory import build
    from causaltraj.io import load_task_weights

    results = {}
    for name, config, ckpt in models:
        exp = build(config, [*args.overrides, *extra], seed=args.seed)
        load_task_weights(exp.task, ckpt)
        results[name] = sensitivity_of(exp.task, exp.datamodule, args.num_batches, args.seed, args.nearest)
    groups = list(dict.fromkeys(g for r in results.values() for g in r))
    head = ["input group", *[f"{n}: {c}" for n in names for c in COLUMNS]]

    def cell(n: str, g: str, c: str) -> str:
        value = results[n].get(g, {}).get(c)
        return "–" if value is None else f"{value:+.3f}" if c == "ade_change" else f"{value:.3f}"

    rows = [[g, *[cell(n, g, c) for n in names for c in COLUMNS]] for g in groups]
    factual = [
        f"{n} {next(iter(results[n].values()))['ade_factual']:.3f}"
        for n in names
        if "ade_factual" in next(iter(results[n].values()), {})
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    text = (
        "Mean displacement of the predictions (m) when each input group is removed or replaced, and the "
        "change of the most likely mode's ADE (m; `ade_change`, positive: the model needs the group):\n\n"
        + markdown_table(head, rows)
        + "\n"
        + (f"\nADE of the most likely mode on the factual input (m): {', '.join(factual)}.\n" if factual else "")
    )
    atomic_write_text(args.out / "sensitivity.md", text)
    fields = ("best_mode", "all_modes", "expected", "ade_factual", "ade_change")
    write_csv(
        args.out / "sensitivity.csv",
        ["model", "group", *fields],
        [[n, g, *[results[n][g].get(c, "") for c in fields]] for n in names for g in results[n]],
    )
    print(text)
    return 0
