"""Can the native model's mode score be learnt from what it reads? (docs/real_data.md, "Why the native
model lost".)

Runs a trained native checkpoint (``causaltraj.models.CausalTraj``) on the first 40 training batches,
records the inputs of its decoder's score MLP (one per mode) and which mode is closest to the truth,
and compares, on the last 20 % of those samples: the model's own score head (top-1 accuracy, cross-
entropy against the best mode; uniform scores give log 20 = 3.00) with a fresh MLP of the same shape
trained for 400 Adam steps on the first 80 % of the same frozen inputs. A fresh probe that learns
where the model's head did not means the inputs hold the ranking and the joint training failed to
find it.

    python scripts/probe_mode_scorer.py CKPT [--config configs/ethucy/causaltraj.yaml] -- OVERRIDES
"""

from __future__ import annotations

import argparse
import itertools
import sys

import torch
import torch.nn.functional as F
from torch import nn


def main(argv: list[str]) -> int:
    rest: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, rest = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("--config", default="configs/ethucy/causaltraj.yaml")
    p.add_argument("--batches", type=int, default=40)
    args = p.parse_args(argv)

    from causaltraj.experiment.factory import build
    from causaltraj.io import load_task_weights
    from causaltraj.metrics.functional import ade_per_mode

    exp = build(args.config, rest, seed=0)
    load_task_weights(exp.task, args.ckpt)
    exp.datamodule.setup("fit")
    model = exp.task.model.eval()
    seen: dict[str, torch.Tensor] = {}
    model.host.decoder.score.register_forward_hook(lambda mod, inp, out: seen.__setitem__("x", inp[0]))
    xs, ys, logits = [], [], []
    with torch.no_grad():
        for batch in itertools.islice(exp.datamodule.train_dataloader(), args.batches):
            pred = model(batch)
            ok = batch.future_mask.any(-1)
            xs.append(seen["x"][ok])
            ys.append(ade_per_mode(pred.trajectories, batch.future, batch.future_mask).argmin(-1)[ok])
            logits.append(pred.mode_logits[ok])
    x, y, own = torch.cat(xs), torch.cat(ys), torch.cat(logits)
    n, k = x.shape[0], x.shape[1]
    cut = int(0.8 * n)
    prior = torch.bincount(y[:cut], minlength=k).max().item() / cut
    print(f"samples {n}, modes {k}; the most frequent best mode (first 80 %): {prior:.3f} of samples")
    acc = (own[cut:].argmax(-1) == y[cut:]).float().mean().item()
    print(
        f"the model's own score head: top-1 {acc:.3f}, cross-entropy {F.cross_entropy(own[cut:], y[cut:]).item():.3f}"
    )
    torch.manual_seed(0)
    probe = nn.Sequential(nn.Linear(x.shape[-1], 64), nn.ReLU(), nn.Linear(64, 1))
    opt = torch.optim.Adam(probe.parameters(), 3e-3)
    for _ in range(400):
        idx = torch.randint(0, cut, (256,))
        loss = F.cross_entropy(probe(x[idx]).squeeze(-1), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        out = probe(x[cut:]).squeeze(-1)
    acc = (out.argmax(-1) == y[cut:]).float().mean().item()
    print(
        f"a fresh probe on the same inputs: top-1 {acc:.3f}, cross-entropy {F.cross_entropy(out, y[cut:]).item():.3f}"
    )
    print(f"uniform scores: cross-entropy {torch.log(torch.tensor(float(k))).item():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
