"""``causaltraj domain-stats``: do the domains of a dataset drive differently? Two-sample KS tests.

The core is dataset-agnostic: :func:`driving_statistics` turns observed tracks (any datamodule's
target history + future, target frame) into per-step speed (m/s), acceleration (m/s², the change of
speed per second) and curvature (1/m, heading change per metre travelled, over steps that move at
least ``min_speed`` m/s); :func:`collect_from_loader` adds the scene's crowding, ``neighbours`` (the
neighbour slots per window that hold a real agent, after the datamodule's cap: what a model sees);
and :func:`ks_table` runs ``scipy.stats.ks_2samp`` on every pair of domains for every statistic.
:func:`main` wires it to a config:

    causaltraj domain-stats --config configs/nuscenes/gru.yaml --split train --output runs/nuscenes/domain_stats
    causaltraj domain-stats --config configs/synthetic/gru.yaml --split train test --group-by split -- \
        --data.test_split shifted        # the synthetic benchmark: source (train) vs shifted (test)

Arguments after ``--`` (or any unknown ``--data.*``) go to LightningCLI, which builds the datamodule
exactly as training does. Output: ``domain_stats.md`` (markdown table) and ``domain_stats.csv`` in
``--output``, both written atomically, and the markdown printed.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv
from causaltraj.tool_args import ToolParser

STATISTICS: tuple[str, ...] = ("speed", "acceleration", "curvature")
# per window rather than per step: how crowded the scenes are (a model's social input)
SCENE_STATISTICS: tuple[str, ...] = ("neighbours",)
COLUMNS: tuple[str, ...] = (
    "statistic",
    "domain_a",
    "domain_b",
    "n_a",
    "n_b",
    "mean_a",
    "mean_b",
    "ks_statistic",
    "p_value",
)


def driving_statistics(xy: np.ndarray, mask: np.ndarray, dt: float, min_speed: float = 0.5) -> dict[str, np.ndarray]:
    """Per-step statistics of tracks ``xy`` N × T × 2 (m) with validity ``mask`` N × T, steps ``dt`` s.

    Returns flat arrays over all tracks: ``speed`` (between two consecutive valid steps),
    ``acceleration`` (between two consecutive speeds), ``curvature`` (|Δheading| / distance of two
    consecutive moving displacements, both faster than ``min_speed``).
    """
    xy, mask = np.asarray(xy, dtype=np.float64), np.asarray(mask, dtype=bool)
    if xy.ndim != 3 or xy.shape[-1] != 2 or mask.shape != xy.shape[:2]:
        raise ValueError(f"driving_statistics: xy must be N x T x 2 and mask N x T, got {xy.shape} and {mask.shape}")
    if dt <= 0:
        raise ValueError(f"driving_statistics: dt must be positive, got {dt}")
    step = xy[:, 1:] - xy[:, :-1]  # N × (T-1) × 2
    ok = mask[:, 1:] & mask[:, :-1]
    dist = np.hypot(step[..., 0], step[..., 1])
    speed = dist / dt
    acc_ok = ok[:, 1:] & ok[:, :-1]
    acc = (speed[:, 1:] - speed[:, :-1]) / dt
    moving = ok & (speed >= min_speed)
    curv_ok = moving[:, 1:] & moving[:, :-1]
    yaw = np.arctan2(step[..., 1], step[..., 0])
    dyaw = np.abs(np.angle(np.exp(1j * (yaw[:, 1:] - yaw[:, :-1]))))
    travelled = 0.5 * (dist[:, 1:] + dist[:, :-1])
    curvature = np.divide(dyaw, travelled, out=np.zeros_like(dyaw), where=travelled > 0)
    return {"speed": speed[ok], "acceleration": acc[acc_ok], "curvature": curvature[curv_ok]}


def ks_table(
    per_domain: Mapping[str, Mapping[str, np.ndarray]], statistics: Sequence[str] = STATISTICS
) -> list[dict[str, object]]:
    """Two-sample KS test for every statistic and every pair of domains (in the mapping's order).

    ``per_domain``: domain name → statistic name → 1-D sample. Pairs where a side has no value get
    NaN statistic and p-value.
    """
    from scipy.stats import ks_2samp

    rows = []
    names = list(per_domain)
    for stat in statistics:
        for a, b in itertools.combinations(names, 2):
            va, vb = np.asarray(per_domain[a][stat], float), np.asarray(per_domain[b][stat], float)
            if len(va) and len(vb):
                res = ks_2samp(va, vb)
                d, p = float(res.statistic), float(res.pvalue)
            else:
                d = p = float("nan")
            rows.append(
                {
                    "statistic": stat,
                    "domain_a": a,
                    "domain_b": b,
                    "n_a": len(va),
                    "n_b": len(vb),
                    "mean_a": float(va.mean()) if len(va) else float("nan"),
                    "mean_b": float(vb.mean()) if len(vb) else float("nan"),
                    "ks_statistic": d,
                    "p_value": p,
                }
            )
    return rows


def to_markdown(rows: Sequence[Mapping[str, object]]) -> str:
    """The KS rows as a markdown table (counts and statistics right-aligned), with a final newline."""
    header = ["statistic", "domain A", "domain B", "n A", "n B", "mean A", "mean B", "KS D", "p-value"]
    cells = [
        [
            r["statistic"],
            r["domain_a"],
            r["domain_b"],
            r["n_a"],
            r["n_b"],
            f"{r['mean_a']:.3f}",
            f"{r['mean_b']:.3f}",
            f"{r['ks_statistic']:.3f}",
            f"{r['p_value']:.3g}",
        ]
        for r in rows
    ]
    return markdown_table(header, cells, align="lllrrrrrr") + "\n"


def write_tables(rows: Sequence[Mapping[str, object]], output: str | Path) -> tuple[Path, Path]:
    """``domain_stats.md`` and ``domain_stats.csv`` in ``output`` (atomic)."""
    output = Path(output)
    md = atomic_write_text(output / "domain_stats.md", to_markdown(rows))
    cs = write_csv(output / "domain_stats.csv", list(COLUMNS), [[r[c] for c in COLUMNS] for r in rows])
    return md, cs


def collect_from_loader(
    loader, dt: float, domain_names: Sequence[str] | None = None, min_speed: float = 0.5, pool: bool = False
) -> dict[str, dict[str, np.ndarray]]:
    """Statistics per domain of every target in ``loader`` (SceneBatches): history positions followed
    by the future where it is given, and each window's ``neighbours`` (real agents among its neighbour
    slots). Domains are named by ``domain_names[id]`` or ``domain <id>``; with ``pool`` every target
    goes into one group, ``all``."""
    import torch

    xs, ms, ds, ns = [], [], [], []
    for batch in loader:
        xy, mask = batch.target_history[..., :2], batch.target_history_mask
        if batch.future is not None:
            xy, mask = torch.cat([xy, batch.future], 1), torch.cat([mask, batch.future_mask], 1)
        xs.append(xy.double().numpy())
        ms.append(mask.numpy())
        ds.append(batch.domain.numpy())
        ns.append(batch.neighbour_mask.sum(-1).numpy())
    if not xs:
        raise ValueError("domain-stats: the loader yielded no batch")
    xy, mask, dom = np.concatenate(xs), np.concatenate(ms), np.concatenate(ds)
    neighbours = np.concatenate(ns).astype(float)
    if pool:
        return {"all": {**driving_statistics(xy, mask, dt, min_speed), "neighbours": neighbours}}
    out = {}
    for d in np.unique(dom):
        name = domain_names[d] if domain_names is not None and 0 <= d < len(domain_names) else f"domain {d}"
        stats = driving_statistics(xy[dom == d], mask[dom == d], dt, min_speed)
        out[name] = {**stats, "neighbours": neighbours[dom == d]}
    return out


def main(argv: Sequence[str]) -> int:
    p = ToolParser(prog="causaltraj domain-stats", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, action="append", help="LightningCLI config(s) of the datamodule")
    p.add_argument(
        "--split",
        nargs="+",
        default=["train"],
        choices=["train", "val", "test"],
        help="split(s) whose targets are pooled",
    )
    p.add_argument(
        "--group-by",
        choices=["domain", "split"],
        default="domain",
        help="compare the samples' domain ids (regions, scenes) or the splits themselves",
    )
    p.add_argument("--output", default="runs/domain_stats")
    p.add_argument("--dt", type=float, default=None, help="seconds per step (default: the datamodule's dt)")
    p.add_argument("--min-speed", type=float, default=0.5, help="m/s below which curvature is not computed")
    args, rest = p.parse_known_args(list(argv))
    rest = [a for a in rest if a != "--"]
    from causaltraj.experiment.factory import build

    dm = build(args.config, rest).datamodule
    dt = args.dt if args.dt is not None else getattr(dm, "dt", None)
    if dt is None:
        hp = getattr(dm, "hparams", {})
        dt = hp.get("dt") if hasattr(hp, "get") else None
    if dt is None:
        raise SystemExit(f"domain-stats: {type(dm).__name__} does not say its step length; pass --dt")
    per_domain: dict[str, dict[str, np.ndarray]] = {}
    for split in args.split:
        dm.setup({"train": "fit", "val": "validate", "test": "test"}[split])
        loader = {"train": dm.train_dataloader, "val": dm.val_dataloader, "test": dm.test_dataloader}[split]()
        names = None if args.group_by == "split" else getattr(dm, "domain_names", None)
        found = collect_from_loader(loader, float(dt), names, args.min_speed, pool=args.group_by == "split")
        for name, stats in found.items():
            key = split if args.group_by == "split" else (name if len(args.split) == 1 else f"{split}: {name}")
            per_domain[key] = stats
    if len(per_domain) < 2:
        print(f"domain-stats: a single group ({', '.join(per_domain)}): nothing to compare")
    rows = ks_table(per_domain, (*STATISTICS, *SCENE_STATISTICS))
    md, cs = write_tables(rows, args.output)
    print(to_markdown(rows), end="")
    print(f"written {md} and {cs}")
    return 0
