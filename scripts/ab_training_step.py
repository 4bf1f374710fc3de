"""Same-process A/B of a training step: the previous forwards against the current ones (docs/training_speed.md).

A test file keeps the previous computation of each optimised method in ``BEFORE`` (class → the
previous ``forward``, or class → {method name: previous method}); ``--before FILE`` names it
(default ``tests/models/test_speed_equivalence.py``, which commit 2d210d1 has for the padding skip
of issue #19; ``tests/baselines/test_cs_lstm.py`` has CS-LSTM's decoder). This script builds a
config's model and the GRU baseline once, then times interleaved training steps (forward, the
config's loss, backward, the config's optimizer step; batch 64 of the validation split) with the
previous methods patched in, with the current ones, and of the GRU, in CPU time of this process
(one torch thread), and prints the medians, the speed-up and both ratios to the GRU. Examples::

    OMP_NUM_THREADS=1 python scripts/ab_training_step.py configs/synthetic/causaltraj.yaml 10 --data.num_val 64
    OMP_NUM_THREADS=1 python scripts/ab_training_step.py --before tests/baselines/test_cs_lstm.py \
        configs/ethucy/cslstm.yaml 10 --data.root data/ethucy --data.scene hotel
"""

from __future__ import annotations

import copy
import statistics
import sys
import time
from pathlib import Path


def previous_methods(path: Path) -> dict[type, dict[str, object]]:
    """``BEFORE`` of the test file ``path``, as class → {method name: previous method}."""
    import importlib.util

    repo = Path(__file__).resolve().parents[1]
    if not path.is_file():
        hint = " (that file is at commit 2d210d1)" if path.name == "test_speed_equivalence.py" else ""
        raise SystemExit(f"--before {path}: no such test file{hint}")
    sys.path.insert(0, str(repo))  # the test files import tests.* helpers
    spec = importlib.util.spec_from_file_location(f"_before_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    before = getattr(module, "BEFORE", None)
    if not isinstance(before, dict):
        raise SystemExit(f"{path}: defines no BEFORE mapping (class → previous forward or {{method: function}})")
    return {cls: fn if isinstance(fn, dict) else {"forward": fn} for cls, fn in before.items()}


def main(argv: list[str]) -> int:
    import argparse

    repo = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", type=Path, default=repo / "tests" / "models" / "test_speed_equivalence.py")
    parser.add_argument("config")
    parser.add_argument("rounds", type=int)
    args, overrides = parser.parse_known_args(argv)
    config, rounds = args.config, args.rounds
    BEFORE = previous_methods(args.before)
    import pytest
    import torch

    from causaltraj.eval.efficiency import gru_baseline, validation_batches
    from causaltraj.experiment.factory import build

    torch.set_num_threads(1)
    exp = build(config, overrides, seed=0)
    single, batch = validation_batches(exp, 64)
    task = exp.task
    model, loss_fn = task.model.train(), task.loss_fn
    opt = task.optimizer_factory([p for m in (model, loss_fn) for p in m.parameters() if p.requires_grad])
    gru, gru_loss = gru_baseline(single).train(), copy.deepcopy(loss_fn)
    gru_opt = task.optimizer_factory([*gru.parameters(), *gru_loss.parameters()])

    def step(net, optimizer, objective) -> None:
        optimizer.zero_grad(set_to_none=True)
        objective(net(batch), batch)["loss"].backward()
        optimizer.step()

    def cpu_s(fn) -> float:
        start = time.process_time()
        fn()
        return time.process_time() - start

    patch = pytest.MonkeyPatch()
    times: dict[str, list[float]] = {"before": [], "after": [], "gru": []}
    for _ in range(2):
        step(model, opt, loss_fn)
        step(gru, gru_opt, gru_loss)
    for _ in range(rounds):
        for variant, measured in times.items():
            if variant == "gru":
                measured.append(cpu_s(lambda: step(gru, gru_opt, gru_loss)))
                continue
            if variant == "before":
                for cls, methods in BEFORE.items():
                    for name, fn in methods.items():
                        patch.setattr(cls, name, fn)
            step(model, opt, loss_fn)  # one untimed step after switching
            measured.append(cpu_s(lambda: step(model, opt, loss_fn)))
            patch.undo()
    med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    print(", ".join(f"{k} {v:.1f}" for k, v in med.items()), f"ms CPU per step (median of {rounds})")
    print(
        f"speed-up after/before {med['before'] / med['after']:.3f}; ratio to the GRU (samples/s): "
        f"before {med['gru'] / med['before']:.3f}, after {med['gru'] / med['after']:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
