"""``causaltraj export``: the exported graph gives PyTorch's outputs (independently recomputed here
with the model's own ``forward`` on a collated batch and the same noise) within 1e-4 m + 1e-4·|x|,
on the export batch and on a batch of another size (dynamic axes).

The ONNX exports run ``torch.export`` (~30–90 s per model on 2 shared cores) and are marked slow;
the adapter and a TorchScript export of a small native model run in the default suite.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from causaltraj.cli import main
from causaltraj.data.batch import collate_samples
from causaltraj.eval.export_adapter import FlatPredictor, input_names, noise_shape, uses_noise
from causaltraj.experiment import build
from causaltraj.io import load_task_weights
from tests.reliability.cli_runs import CONFIGS

SMALL = ["--data.num_train", "32", "--data.num_val", "24", "--data.num_test", "24"]
TINY_NATIVE = ["--model.init_args.model.init_args.dim", "16"]
ATOL = RTOL = 1e-4


def _model_and_batches(config: str, overrides: list[str], ckpt=None):
    cli = build(config, [*SMALL, *overrides], seed=0)
    if ckpt is not None:
        load_task_weights(cli.model, ckpt)
    model = cli.model.model.eval()
    cli.datamodule.setup("validate")
    ds = cli.datamodule.datasets["val"]
    return model, [collate_samples([ds[i] for i in idx]) for idx in (range(8), range(8, 13))]


def _pytorch(model, batch, seed):
    """The model's own forward on the SceneBatch (no adapter), with the noise the CLI feeds."""
    noise = None
    if uses_noise(model):
        noise = torch.randn(noise_shape(model, batch), generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        pred = model(batch, noise) if noise is not None else model(batch)
    return pred, noise


def _json(capsys) -> dict:
    return json.loads([line for line in capsys.readouterr().out.splitlines() if line.startswith("{")][-1])


def test_adapter_reproduces_the_model_and_varies_with_the_noise():
    model, (batch, _) = _model_and_batches(str(CONFIGS / "gru_causal_v1.yaml"), [])  # strata: a noise input
    pred, noise = _pytorch(model, batch, 0)
    flat = FlatPredictor(model, input_names(batch), with_scales=True)
    assert flat.all_input_names[-1] == "noise" and "future" not in flat.all_input_names
    out = flat(*flat.example_inputs(batch, noise))
    assert torch.equal(out[0], pred.trajectories) and torch.equal(out[1], pred.mode_logits)
    other = flat(*flat.example_inputs(batch, noise + 1.0))
    assert not torch.equal(other[0], out[0])  # the noise input really feeds the strata
    with pytest.raises(ValueError, match="pass the noise"):
        flat.example_inputs(batch, None)


def test_torchscript_export_of_the_native_model_matches_pytorch(tmp_path, capsys):
    out = tmp_path / "native.pt"
    config = str(CONFIGS / "causaltraj.yaml")
    assert (
        main(
            [
                "export",
                "--config",
                config,
                "--format",
                "torchscript",
                "--out",
                str(out),
                "--batch-size",
                "8",
                "--repeats",
                "2",
                "--",
                *SMALL,
                *TINY_NATIVE,
            ]
        )
        == 0
    )
    report = _json(capsys)
    assert report["within_tolerance"] and report["second_batch"] == 5 and report["exported_ms"] > 0
    model, batches = _model_and_batches(config, TINY_NATIVE)
    module = torch.jit.load(str(out))
    flat = FlatPredictor(model, input_names(batches[0]), with_scales=True)
    for seed, batch in enumerate(batches):
        pred, noise = _pytorch(model, batch, seed)
        with torch.no_grad():
            traj, logits, _ = module(*flat.example_inputs(batch, noise))
        torch.testing.assert_close(traj, pred.trajectories, atol=ATOL, rtol=RTOL)
        torch.testing.assert_close(logits, pred.mode_logits, atol=ATOL, rtol=RTOL)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["causaltraj", "gru_causal", "gru_causal_v1"])
def test_onnx_export_of_trained_native_and_wrapped_models_matches_pytorch(tmp_path, capsys, monkeypatch, name):
    import onnxruntime as ort

    config = str(CONFIGS / f"{name}.yaml")
    extra = TINY_NATIVE if name == "causaltraj" else []
    monkeypatch.chdir(tmp_path)
    assert (
        main(
            [
                "fit",
                "--config",
                config,
                *SMALL,
                *extra,
                "--trainer.max_epochs",
                "1",
                "--trainer.limit_train_batches",
                "2",
                "--trainer.limit_val_batches",
                "1",
                "--trainer.enable_progress_bar",
                "false",
            ]
        )
        == 0
    )
    ckpt = next((tmp_path / "runs").rglob("last.ckpt"))
    out = tmp_path / f"{name}.onnx"
    assert (
        main(
            [
                "export",
                "--config",
                config,
                "--ckpt",
                str(ckpt),
                "--format",
                "onnx",
                "--out",
                str(out),
                "--batch-size",
                "8",
                "--repeats",
                "3",
                "--",
                *SMALL,
                *extra,
            ]
        )
        == 0
    )
    report = _json(capsys)
    assert report["within_tolerance"] and report["speedup"] > 0
    model, batches = _model_and_batches(config, extra, ckpt)
    untrained, _ = _model_and_batches(config, extra)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    for seed, batch in enumerate(batches):
        pred, noise = _pytorch(model, batch, seed)
        feeds = {n: getattr(batch, n).numpy() for n in names if n != "noise"}
        if noise is not None:
            feeds["noise"] = noise.numpy()
        traj, logits = session.run(["trajectories", "mode_logits"], feeds)
        np.testing.assert_allclose(traj, pred.trajectories.numpy(), atol=ATOL, rtol=RTOL)
        np.testing.assert_allclose(logits, pred.mode_logits.numpy(), atol=ATOL, rtol=RTOL)
        # the checkpoint's weights are the ones exported
        assert not np.allclose(traj, _pytorch(untrained, batch, seed)[0].trajectories.numpy(), atol=1e-3)
