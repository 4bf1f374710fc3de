"""``causaltraj eval generalisation``: train on each domain, test on every domain (paper Figure 4).

For each model config and each training domain ``d`` the model is trained on ``d`` (or loaded with
``--ckpts [MODEL/]d=PATH``) and tested on every domain ``e``; the matrix entry (d, e) is the test metric. The
diagonal is the in-domain test. Beside the matrix, two-sample Kolmogorov–Smirnov tests compare the
domains' test splits on per-step speed, acceleration and curvature of the targets (the statistics of
``causaltraj domain-stats``, :mod:`causaltraj.eval.domain_statistics`), as the paper does to show that
its regions differ.

How domains are selected:

* the synthetic benchmark (``SyntheticDataModule``, default domains ``source shifted``): training
  on ``d`` sets ``train_domain = d``; testing on ``e`` uses ``test_split = iid`` when ``e == d``,
  else ``shifted`` (the test scenes of a domain are the same whichever domain was trained on);
* any other datamodule: ``--train-attr A --test-attr B`` name its attributes; training on ``d`` sets
  ``A = d`` and testing on ``e`` sets ``B = e`` (e.g. a nuScenes datamodule's region). For ETH/UCY,
  ``--train-attr scene --test-attr scene --domains eth hotel univ zara1 zara2`` gives the
  leave-one-scene-out matrix: row d is the model trained *without* scene d, column e its test on
  scene e's test file (so off-diagonal cells are scenes seen in training, the diagonal is the
  standard held-out result).

Writes ``generalisation.md`` / ``generalisation.csv`` (one row per model × train × test domain, every
metric), ``domain_ks.csv`` and ``generalisation.png`` (one heatmap per model). Resumable: each finished
cell is stored under ``OUT/<name>_<train domain>/results/`` and skipped when the command is rerun. Example::

    causaltraj eval generalisation --configs configs/synthetic/gru.yaml --max-epochs 4 \\
        --out runs/eval/generalisation
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from causaltraj.eval.tables import (
    atomic_write_bytes,
    atomic_write_text,
    fmt,
    markdown_table,
    write_csv,
)
from causaltraj.experiment.factory import build, datamodule_dt, parse_run
from causaltraj.experiment.protocol import TestCondition, checking_settings_only, run_conditions
from causaltraj.experiment.record import RunRecord
from causaltraj.tool_args import ToolParser


class SyntheticDomains:
    """Domain selection of :class:`~causaltraj.data.synthetic_datamodule.SyntheticDataModule`."""

    default = ("source", "shifted")

    def train_on(self, dm, domain: str) -> None:
        dm.train_domain = domain
        dm.datasets.clear()

    def test_on(self, dm, train: str, test: str) -> None:
        dm.train_domain = train
        dm.test_split = "iid" if test == train else "shifted"
        if dm.domain_of("test") != test:
            raise ValueError(f"synthetic benchmark: cannot test on domain {test!r} (domains: source, shifted)")
        dm.datasets.pop("test", None)


class AttributeDomains:
    """Domains selected by datamodule attributes: ``train_attr`` before fitting, ``test_attr`` before
    each test (the test dataset is rebuilt)."""

    default: tuple[str, ...] = ()

    def __init__(self, train_attr: str, test_attr: str) -> None:
        self.train_attr, self.test_attr = train_attr, test_attr

    def _set(self, dm, attr: str, value: str) -> None:
        if not hasattr(dm, attr):
            raise ValueError(f"{type(dm).__name__} has no attribute {attr!r} to select a domain")
        setattr(dm, attr, value)

    def train_on(self, dm, domain: str) -> None:
        self._set(dm, self.train_attr, domain)
        dm.datasets.clear()

    def test_on(self, dm, train: str, test: str) -> None:
        self._set(dm, self.test_attr, test)
        dm.datasets.pop("test", None)


def domain_adapter(dm, train_attr: str | None, test_attr: str | None):
    if train_attr or test_attr:
        return AttributeDomains(train_attr or test_attr, test_attr or train_attr)
    from causaltraj.data.synthetic_datamodule import SyntheticDataModule

    if isinstance(dm, SyntheticDataModule):
        return SyntheticDomains()
    raise ValueError(f"{type(dm).__name__}: name the attributes that select domains with --train-attr/--test-attr")


def run_model(
    spec: str,
    domains: list[str],
    seed: int,
    overrides: list[str],
    ckpts: dict[str, str],
    out_dir: Path,
    train_attr: str | None,
    test_attr: str | None,
) -> list[RunRecord]:
    """The matrix of one model: train on each domain (fresh model each time, in
    ``out_dir/<name>_<domain>``), test on every domain. Finished cells are stored there and skipped
    when the command is rerun."""
    name, config, own = parse_run(spec)
    cells: list[RunRecord] = []
    for train in domains:
        holder: dict[str, Any] = {}

        def prepare(exp, train: str = train, holder: dict[str, Any] = holder) -> None:
            holder["adapter"] = domain_adapter(exp.datamodule, train_attr, test_attr)
            holder["adapter"].train_on(exp.datamodule, train)

        def condition(test: str, train: str = train, holder: dict[str, Any] = holder) -> TestCondition:
            return TestCondition(
                key=f"test={test}",
                fields={"train_domain": train, "test_domain": test},
                apply=lambda dm: holder["adapter"].test_on(dm, train, test),
            )

        cells += run_conditions(
            name,
            config,
            [*own, *overrides],
            seed,
            out_dir / f"{name}_{train}",
            [condition(test) for test in domains],
            ckpt=ckpts.get(train),
            prepare=prepare,
            extra_settings={"train_attr": train_attr, "test_attr": test_attr, "domains": list(domains)},
        )
    return cells


# ---- domain statistics (the KS machinery of ``causaltraj domain-stats``)


def domain_behaviour(dm, dt: float) -> dict[str, np.ndarray]:
    """Per-step speed / acceleration / curvature of every target in the datamodule's test split
    (history followed by future), by :func:`causaltraj.eval.domain_statistics.collect_from_loader`;
    the split is one domain, so the per-domain-id groups are merged."""
    from causaltraj.eval.domain_statistics import STATISTICS, collect_from_loader

    dm.setup("test")
    groups = collect_from_loader(dm.test_dataloader(), dt)
    return {s: np.concatenate([g[s] for g in groups.values()]) for s in STATISTICS}


def domain_ks(
    spec: str,
    domains: list[str],
    seed: int,
    overrides: list[str],
    train_attr: str | None,
    test_attr: str | None,
    dt: float | None = None,
) -> list[dict[str, object]]:
    """KS rows (:func:`causaltraj.eval.domain_statistics.ks_table`) between the domains' test splits."""
    from causaltraj.eval.domain_statistics import ks_table

    _, config, own = parse_run(spec)
    dm = build(config, [*own, *overrides], seed).datamodule
    dt = dt or datamodule_dt(dm)
    if dt is None:
        raise ValueError(f"{type(dm).__name__} exposes no step length: pass --dt (seconds) or --no-ks")
    adapter = domain_adapter(dm, train_attr, test_attr)
    per_domain = {}
    for d in domains:
        adapter.train_on(dm, d)
        adapter.test_on(dm, d, d)
        per_domain[d] = domain_behaviour(dm, dt)
    return ks_table(per_domain)


# ---- outputs


def matrix(cells: list[RunRecord], model: str, domains: list[str], metric: str) -> np.ndarray:
    """``len(domains) × len(domains)`` values of ``metric`` (rows: train, columns: test; NaN = missing)."""
    m = np.full((len(domains), len(domains)), np.nan)
    for c in cells:
        if c.name == model and metric in c.metrics:
            m[domains.index(c.train_domain), domains.index(c.test_domain)] = c.metrics[metric]
    return m


def heatmap_png(cells: list[RunRecord], domains: list[str], metric: str) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = list(dict.fromkeys(c.name for c in cells))
    n = len(domains)
    fig = Figure(figsize=(1.2 + 1.3 * n * len(models), 1.0 + 1.1 * n))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(models), squeeze=False)
    for ax, model in zip(axes[0], models, strict=True):
        m = matrix(cells, model, domains, metric)
        im = ax.imshow(m, cmap="viridis_r")
        for (i, j), v in np.ndenumerate(m):
            ax.text(
                j,
                i,
                "—" if np.isnan(v) else f"{v:.2f}",
                ha="center",
                va="center",
                color="white" if np.isfinite(v) and v > np.nanmean(m) else "black",
                fontsize=9,
            )
        ax.set_xticks(range(n), domains, rotation=30)
        ax.set_yticks(range(n), domains)
        ax.set_xlabel("test domain")
        ax.set_ylabel("train domain")
        ax.set_title(f"{model}: {metric}")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def write_outputs(
    cells: list[RunRecord], domains: list[str], metric: str, ks_rows: list[dict[str, object]], out_dir: Path
) -> dict[str, Path]:
    models = list(dict.fromkeys(c.name for c in cells))
    md: list[str] = []
    for model in models:
        m = matrix(cells, model, domains, metric)
        rows = [[f"train {d}", *[fmt(None if np.isnan(v) else float(v)) for v in m[i]]] for i, d in enumerate(domains)]
        md += [
            f"{model}: {metric}, rows = training domain, columns = test domain",
            "",
            markdown_table(["", *[f"test {d}" for d in domains]], rows),
            "",
        ]
        diag = np.diag(m)
        off = m[~np.eye(len(domains), dtype=bool)]
        if np.isfinite(diag).all() and off.size and np.isfinite(off).all():
            md += [
                (
                    f"mean of the diagonal (train domain = test domain) {diag.mean():.3f}, mean off the "
                    f"diagonal {off.mean():.3f} ({100 * (off.mean() / diag.mean() - 1):+.1f} %)"
                ),
                "",
            ]
    if ks_rows:
        from causaltraj.eval.domain_statistics import to_markdown

        md += [
            (
                "Two-sample Kolmogorov–Smirnov tests between the domains' test splits (per-step target "
                "speed m/s, acceleration m/s², curvature 1/m; `causaltraj domain-stats` statistics)"
            ),
            "",
            to_markdown(ks_rows),
        ]
    errors = [f"- {c.name} train {c.train_domain} / test {c.test_domain}: {c.error}" for c in cells if c.error]
    if errors:
        md += ["errors:", *errors, ""]
    names = sorted({k for c in cells for k in c.metrics})
    paths = {
        "md": atomic_write_text(out_dir / "generalisation.md", "\n".join(md)),
        "csv": write_csv(
            out_dir / "generalisation.csv",
            ["model", "train_domain", "test_domain", *names, "error"],
            [[c.name, c.train_domain, c.test_domain, *[c.metrics.get(k) for k in names], c.error] for c in cells],
        ),
    }
    if ks_rows:
        from causaltraj.eval.domain_statistics import COLUMNS

        paths["ks"] = write_csv(out_dir / "domain_ks.csv", list(COLUMNS), [[r[c] for c in COLUMNS] for r in ks_rows])
    if any(c.metrics for c in cells):
        paths["png"] = atomic_write_bytes(out_dir / "generalisation.png", heatmap_png(cells, domains, metric))
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj eval generalisation", description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", required=True, help="configs or NAME::CONFIG::OVERRIDES specs")
    parser.add_argument("--domains", nargs="+", default=None, help="default: source shifted (synthetic)")
    parser.add_argument("--train-attr", default=None, help="datamodule attribute selecting the training domain")
    parser.add_argument("--test-attr", default=None, help="datamodule attribute selecting the test domain")
    parser.add_argument(
        "--ckpts",
        nargs="*",
        default=[],
        metavar="[MODEL/]DOMAIN=PATH",
        help="checkpoints already trained on a domain (MODEL: the run's name, needed with "
        "several configs); the other (model, domain) pairs are trained",
    )
    parser.add_argument("--metric", default="minADE_5", help="metric of the matrix and heatmap")
    parser.add_argument("--no-ks", action="store_true", help="skip the Kolmogorov–Smirnov statistics")
    parser.add_argument(
        "--dt", type=float, default=None, help="step length (s) for the KS statistics when the datamodule exposes none"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-epochs", type=int, default=None)
    parser.add_argument("--out", default="runs/eval/generalisation")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every config, after --")
    args = parser.parse_args(argv)
    names = [parse_run(spec)[0] for spec in args.configs]
    ckpts: dict[str, dict[str, str]] = {n: {} for n in names}
    for item in args.ckpts:
        key, sep, path = item.partition("=")
        model, _, domain = key.rpartition("/")
        if not sep or not domain or (not model and len(names) != 1) or (model and model not in ckpts):
            parser.error(f"--ckpts {item!r}: expected [MODEL/]DOMAIN=PATH with MODEL one of {names}")
        ckpts[model or names[0]][domain] = path
    domains = args.domains or list(SyntheticDomains.default)
    if len(domains) < 2:
        parser.error("need at least two domains")
    overrides = list(args.overrides)
    if args.max_epochs is not None:
        overrides += ["--trainer.max_epochs", str(args.max_epochs)]
    out = Path(args.out)
    cells: list[RunRecord] = []
    with checking_settings_only():  # every run folder against its settings, before the first run
        for i, spec in enumerate(args.configs):
            run_model(spec, domains, args.seed, overrides, ckpts[names[i]], out, args.train_attr, args.test_attr)
    for i, spec in enumerate(args.configs):
        print(f"[generalisation] {i + 1}/{len(args.configs)}: {spec}", flush=True)
        cells += run_model(spec, domains, args.seed, overrides, ckpts[names[i]], out, args.train_attr, args.test_attr)
    ks_rows = (
        []
        if args.no_ks
        else domain_ks(
            args.configs[0], domains, args.seed, list(args.overrides), args.train_attr, args.test_attr, args.dt
        )
    )
    paths = write_outputs(cells, domains, args.metric, ks_rows, out)
    print(paths["md"].read_text())
    print(f"[generalisation] wrote {', '.join(str(p) for p in paths.values())}")
    return 1 if all(c.error for c in cells) else 0
