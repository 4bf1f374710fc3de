"""``causaltraj bench --config FILE``: efficiency of a config's model against the GRU baseline.

Builds the model of the config and, in the same process, the GRU baseline with the dataset's input
sizes; feeds both the same batches from the config's datamodule (validation split) and reports
trainable parameters (and all parameters in the JSON line: a frozen backdoor still runs), checkpoint
size (state dict serialised in memory), median latency per scene at
batch 1, and throughput at batch ``--batch-size`` (scenes/s), each with its ratio to the GRU. Prints a
markdown table and one JSON line. Ratios measured in one process hold on a noisy machine; absolute
figures depend on it (``--threads`` fixes torch's thread count).
"""

from __future__ import annotations

import io
import json
import platform
import statistics
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from causaltraj.tool_args import ToolParser

if TYPE_CHECKING:  # torch is imported where it is used, so that `causaltraj bench --help` starts fast
    from torch import nn


def _checkpoint_mb(model: nn.Module) -> float:
    import torch

    buffer = io.BytesIO()
    torch.save(model.state_dict(), buffer)
    return buffer.tell() / 2**20


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeats`` calls, after ``warmup`` calls
    (allocators, lazy initialisation)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def measure(model: nn.Module, single, batch, repeats: int) -> dict[str, float]:
    import torch

    model.eval()
    with torch.no_grad():
        latency = median_ms(lambda: model(single), repeats)
        batch_ms = median_ms(lambda: model(batch), max(3, repeats // 5))
    return {
        "params": float(sum(p.numel() for p in model.parameters() if p.requires_grad)),
        "params_total": float(sum(p.numel() for p in model.parameters())),
        "checkpoint_mb": _checkpoint_mb(model),
        "latency_ms": latency,
        "throughput": batch.batch_size / (batch_ms / 1e3),
    }


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj bench", description=__doc__.split("\n")[0])
    parser.add_argument("--config", required=True)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides after --, e.g. -- --data.num_val 128")
    args = parser.parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from causaltraj.baselines import GRUPredictor
    from causaltraj.data.batch import collate_samples
    from causaltraj.eval.compare import _build

    cli = _build(args.config, 0, list(args.overrides))
    model, dm = cli.model.model, cli.datamodule
    dm.setup("validate")
    dataset = dm.datasets["val"]
    if len(dataset) < args.batch_size:
        parser.error(f"the validation split has {len(dataset)} samples, fewer than --batch-size {args.batch_size}")
    single = collate_samples([dataset[0]])
    batch = collate_samples([dataset[i] for i in range(args.batch_size)])
    feats = single.target_history.shape[-1]
    map_feats = None if single.map_polylines is None else single.map_polylines.shape[-1]
    baseline = GRUPredictor(future_steps=single.future.shape[1], agent_features=feats,
                            map_features=map_feats or 8, use_map=map_feats is not None)
    ours, ref = measure(model, single, batch, args.repeats), measure(baseline, single, batch, args.repeats)
    name = type(model).__name__
    print(f"machine: {platform.machine()} {platform.processor() or ''}, torch threads {torch.get_num_threads()}")
    print(f"| model | params | checkpoint MB | latency ms (batch 1) | throughput scenes/s (batch {args.batch_size}) |")
    print("|---|---|---|---|---|")
    for label, m in ((name, ours), ("GRUPredictor (baseline)", ref)):
        print(f"| {label} | {int(m['params']):,} | {m['checkpoint_mb']:.2f} | {m['latency_ms']:.1f} | {m['throughput']:.0f} |")
    ratios = {k: ours[k] / ref[k] for k in ours}
    print(f"| ratio {name} / GRU | {ratios['params']:.2f} | {ratios['checkpoint_mb']:.2f} | "
          f"{ratios['latency_ms']:.2f} | {ratios['throughput']:.2f} |")
    print(json.dumps({"config": args.config, "model": name, **ours,
                      "baseline": ref, "ratios": ratios, "threads": torch.get_num_threads()}))
    return 0
