"""``causaltraj eval efficiency``: the ``causaltraj bench`` figures of several configs in one table
(paper Table 6), measured in one process so the rows are comparable.

Per config: trainable and total parameters, checkpoint size (state dict serialised in memory, MB),
median latency per scene at batch 1 (ms) and throughput at batch ``--batch-size`` (scenes/s), on the
validation split's first scenes, with the ratio of each figure to the first config's. Weights are
those a fresh build gives (timing does not depend on them) unless ``--ckpts`` loads trained ones.
Writes ``efficiency.md`` and ``efficiency.csv``. Example::

    causaltraj eval efficiency --configs configs/synthetic/gru.yaml configs/synthetic/gru_causal.yaml \\
        configs/synthetic/causaltraj.yaml --threads 1 --out runs/eval/efficiency -- --data.num_val 64
"""

from __future__ import annotations

import platform
from pathlib import Path

from causaltraj.eval.bench import measure
from causaltraj.eval.compare import _build, failure_message, parse_run
from causaltraj.eval.tables import atomic_write_text, fmt, markdown_table, write_csv
from causaltraj.tool_args import ToolParser

FIGURES = ("params", "params_total", "checkpoint_mb", "latency_ms", "throughput")


def measure_config(spec: str, batch_size: int, repeats: int, overrides: list[str],
                   ckpt: str | None = None) -> dict[str, float]:
    """:func:`causaltraj.eval.bench.measure` of one config's model on its validation scenes."""
    from causaltraj.data.batch import collate_samples

    _, config, own = parse_run(spec)
    cli = _build(config, 0, [*own, *overrides])
    task, dm = cli.model, cli.datamodule
    if ckpt is not None:
        from causaltraj.eval.export import load_task_weights

        load_task_weights(task, ckpt)  # names a damaged file or a checkpoint of another model
    dm.setup("validate")
    dataset = dm.datasets["val"]
    if len(dataset) < batch_size:
        raise ValueError(f"{config}: the validation split has {len(dataset)} samples, fewer than --batch-size "
                         f"{batch_size}")
    single = collate_samples([dataset[0]])
    batch = collate_samples([dataset[i] for i in range(batch_size)])
    return measure(task.model, single, batch, repeats)


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj eval efficiency", description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", required=True, help="configs or NAME::CONFIG::OVERRIDES specs")
    parser.add_argument("--ckpts", nargs="*", default=None, help="optional trained weights, one per config")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--threads", type=int, default=None, help="torch's thread count (default: unchanged)")
    parser.add_argument("--out", default="runs/eval/efficiency")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every config, after --")
    args = parser.parse_args(argv)
    import torch

    if args.ckpts is not None and len(args.ckpts) != len(args.configs):
        parser.error("--ckpts needs one checkpoint per config")
    if args.threads:
        torch.set_num_threads(args.threads)
    rows: list[tuple[str, str, dict[str, float] | None, str | None]] = []
    for i, spec in enumerate(args.configs):
        name, config, _ = parse_run(spec)
        print(f"[efficiency] {i + 1}/{len(args.configs)}: {spec}", flush=True)
        try:
            figures = measure_config(spec, args.batch_size, args.repeats, list(args.overrides),
                                     args.ckpts[i] if args.ckpts else None)
            rows.append((name, config, figures, None))
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failed config is a row with its error
            rows.append((name, config, None, failure_message(exc)))
    ref_name, ref = next(((n, f) for n, _, f, _ in rows if f), ("—", None))
    machine = f"{platform.machine()} {platform.processor() or ''}".strip()
    header = ["model", "trainable params", "all params", "checkpoint MB", "latency ms (batch 1)",
              f"throughput scenes/s (batch {args.batch_size})", "latency ratio", "error"]
    table = []
    for name, _, f, err in rows:
        if f is None:
            table.append([name, "—", "—", "—", "—", "—", "—", err])
            continue
        table.append([name, f"{int(f['params']):,}", f"{int(f['params_total']):,}", fmt(f["checkpoint_mb"], 2),
                      fmt(f["latency_ms"], 2), f"{f['throughput']:.0f}",
                      fmt(f["latency_ms"] / ref["latency_ms"], 2), ""])
    text = (f"machine: {machine}, torch threads {torch.get_num_threads()}, {args.repeats} repeats, "
            f"latency ratio against {ref_name}\n\n" + markdown_table(header, table) + "\n")
    out = Path(args.out)
    md_path = atomic_write_text(out / "efficiency.md", text)
    csv_path = write_csv(out / "efficiency.csv", ["model", "config", *FIGURES, "threads", "error"],
                         [[n, c, *[None if f is None else f[k] for k in FIGURES], torch.get_num_threads(), e]
                          for n, c, f, e in rows])
    print(text)
    print(f"[efficiency] wrote {md_path} and {csv_path}")
    return 1 if ref is None else 0
