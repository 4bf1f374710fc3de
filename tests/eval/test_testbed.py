"""``causaltraj testbed``: a tiny end-to-end sweep, resumability and the report's paired tables."""

import csv
import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from causaltraj.eval import testbed
from causaltraj.eval.testbed import GROUP_NAMES, TestbedSize, main, report

_IMPORTED_AT = time.time()  # before any run of this module records a commit

TINY = [
    "--num-train",
    "96",
    "--num-val",
    "32",
    "--num-test",
    "64",
    "--epochs",
    "1",
    "--batch-size",
    "32",
    "--hidden-dim",
    "8",
]


def test_sweep_is_resumable_and_report_pairs_by_seed(tmp_path):
    out = tmp_path / "tb"
    args = [
        "run",
        "--pair",
        "map_confounded",
        "--methods",
        "erm",
        "reweight",
        "oracle",
        "--seeds",
        "0",
        "1",
        "--out",
        str(out),
        *TINY,
    ]
    assert main(args) == 0
    results = sorted(out.glob("map_confounded/*/seed_*/result.json"))
    assert len(results) == 6
    stamps = {p: p.stat().st_mtime_ns for p in results}
    assert main(args) == 0  # every run finished: nothing is retrained
    assert {p: p.stat().st_mtime_ns for p in results} == stamps
    record = json.loads(results[0].read_text())
    assert set(record["test"]["effects"]) == {"do(A)", "do(C)"}
    assert record["test"]["effects"]["do(A)"]["true"] == 0.0  # the zebra style causes nothing
    groups = record["test"]["groups"]
    assert sum(g["count"] for g in groups.values()) == 64
    text = report(out)
    assert "regret vs oracle" in text and "| reweight | overall |" in text
    rows = list(csv.DictReader(open(out / "testbed.csv")))
    assert {r["method"] for r in rows} == {"erm", "reweight", "oracle"} and len(rows) == 12
    # regret is the per-seed difference, not a difference of means over unpaired runs
    by = {(r["metric"], r["method"], int(r["seed"])): float(r["overall"]) for r in rows}
    d = [by[("minADE_1", "erm", s)] - by[("minADE_1", "oracle", s)] for s in (0, 1)]
    assert f"{np.mean(d):.3f}" in text


def test_report_without_results_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no testbed results"):
        report(tmp_path)


def test_per_group_errors_equal_an_independent_computation():
    """evaluate()'s group means against a direct numpy computation on the same predictions."""
    from causaltraj.data.synthetic import generate_scenes
    from causaltraj.data.synthetic_datamodule import scene_groups

    torch.manual_seed(0)
    size = TestbedSize(num_test=48, hidden_dim=8)
    model = testbed.build_model(testbed.METHODS["erm"], size)
    out = testbed.evaluate(model, "history_confounded", testbed.METHODS["erm"], size, seed=3)
    dm = testbed.datamodule("history_confounded", testbed.METHODS["erm"], size, 3)
    scenes = generate_scenes(48, "brake_test", seed=dm.split_seed("brake_test", "test"), config=dm.config)
    traj, _ = testbed.predict(model, scenes, 3)
    ade = np.linalg.norm(traj[:, 0].numpy() - scenes.future, axis=-1).mean(-1)
    g = scene_groups(scenes)
    for i, name in enumerate(testbed.GROUP_NAMES):
        if (g == i).any():
            assert out["groups"][name]["minADE_1"] == pytest.approx(ade[g == i].mean(), rel=1e-5)
    assert out["overall"]["minADE_1"] == pytest.approx(ade.mean(), rel=1e-5)


def test_splice_replaces_only_the_generated_block():
    from causaltraj.eval.testbed import BEGIN, END, splice

    doc = f"intro\n{BEGIN}\nold\n{END}\noutro\n"
    assert splice(doc, "new") == f"intro\n{BEGIN}\nnew\n{END}\noutro\n"
    assert splice("", "t") == f"{BEGIN}\nt\n{END}\n"


def test_backdoor_runs_record_strata_diagnostics_and_weights(tmp_path):
    """A backdoor method's record carries the strata diagnostics and the report tabulates them; every
    run leaves its weights in a checksummed file that loads back into the same architecture, which
    then reproduces the recorded metrics and the recorded diagnostics (an independent call of
    ``probe_strata`` on the same test scenes)."""
    from causaltraj.data.batch import collate_samples
    from causaltraj.data.synthetic import MAP_FEATURES, generate_scenes
    from causaltraj.io import load_checked
    from causaltraj.plugins.strata import probe_strata

    out = tmp_path / "tb"
    assert (
        main(
            [
                "run",
                "--pair",
                "map_confounded",
                "--methods",
                "erm",
                "backdoor_only",
                "--seeds",
                "0",
                "--out",
                str(out),
                *TINY,
            ]
        )
        == 0
    )
    record = json.loads((out / "map_confounded/backdoor_only/seed_0/result.json").read_text())
    strata = record["test"]["strata"]
    assert set(testbed.STRATA_COLUMNS) <= set(strata)
    assert "strata" not in json.loads((out / "map_confounded/erm/seed_0/result.json").read_text())["test"]
    text = report(out)
    assert "| backdoor_only | 1 |" in text and "crosswalk probe: strata" in text

    size = TestbedSize(num_train=96, num_val=32, num_test=64, epochs=1, batch_size=32, hidden_dim=8)
    for method in ("erm", "backdoor_only"):
        model = testbed.build_model(testbed.METHODS[method], size)
        model.load_state_dict(load_checked(out / f"map_confounded/{method}/seed_0/model.pt"))
        first = json.loads((out / f"map_confounded/{method}/seed_0/result.json").read_text())["test"]
        again = testbed.evaluate(model, "map_confounded", testbed.METHODS[method], size, seed=0)
        assert again["overall"]["minADE_1"] == pytest.approx(first["overall"]["minADE_1"], rel=1e-6)
    dm = testbed.datamodule("map_confounded", testbed.METHODS["backdoor_only"], size, 0)
    scenes = generate_scenes(64, "zone_test", seed=dm.split_seed("zone_test", "test"), config=dm.config)
    ds = testbed.SyntheticTrajectoryDataset(scenes, "check")
    direct = probe_strata(model, collate_samples([ds[i] for i in range(64)]), MAP_FEATURES, seed=0)
    assert direct == pytest.approx(strata, rel=1e-5)


def test_map_blind_control_cannot_see_the_map():
    """The map-blind control predicts the same whatever the map says: its predicted effect of the
    zebra style and of removing every polyline is exactly zero, while the plain host's is not."""
    from causaltraj.data.batch import collate_samples
    from causaltraj.data.batch_interventions import remove_map
    from causaltraj.data.synthetic import generate_scenes

    torch.manual_seed(0)
    size = TestbedSize(num_test=32, hidden_dim=8)
    blind = testbed.build_model(testbed.METHODS["map_blind"], size)
    plain = testbed.build_model(testbed.METHODS["erm"], size)
    ds = testbed.SyntheticTrajectoryDataset(generate_scenes(32, "zone_test", seed=5), "check")
    batch = collate_samples([ds[i] for i in range(32)])
    blind.eval(), plain.eval()
    with torch.no_grad():
        assert torch.equal(blind(batch).trajectories, blind(remove_map(batch)).trajectories)
        assert not torch.allclose(plain(batch).trajectories, plain(remove_map(batch)).trajectories)
    out = testbed.evaluate(blind, "map_confounded", testbed.METHODS["map_blind"], size, seed=0)
    assert out["effects"]["do(A)"]["predicted"] == 0.0


def _record(pair: str, method: str, seed: int, overall: float, do_a: float) -> dict:
    """A result.json of the shape ``run_cell`` writes, with chosen numbers."""
    groups = {g: {"minADE_1": overall + i, "minFDE_1": 2 * overall, "count": 10} for i, g in enumerate(GROUP_NAMES)}
    return {
        "pair": pair,
        "method": method,
        "seed": seed,
        "size": {"num_modes": 1},
        "fit": {"fit_seconds": 1.0, "epochs": 1},
        "test": {
            "overall": {"minADE_1": overall, "minFDE_1": 2 * overall},
            "groups": groups,
            "effects": {"do(A)": {"error": do_a, "true": 0.0}, "do(C)": {"error": 1.0, "true": 1.0}},
        },
    }


def test_summary_and_control_tables_are_per_seed_differences(tmp_path):
    values = {  # (method, seed) → (overall minADE_1, do(A) error)
        ("erm", 0): (3.0, 2.0),
        ("erm", 1): (4.0, 3.0),
        ("erm", 2): (5.0, 1.0),
        ("backdoor_strata", 0): (2.5, 0.0),
        ("backdoor_strata", 1): (4.5, 0.0),
        ("backdoor_strata", 2): (4.0, 0.0),
        ("map_blind", 0): (2.0, 0.0),
        ("map_blind", 1): (4.0, 0.0),  # seed 2 missing: the control pair has two seeds
    }
    for (method, seed), (overall, do_a) in values.items():
        path = tmp_path / "map_confounded" / method / f"seed_{seed}" / "result.json"
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps(_record("map_confounded", method, seed, overall, do_a)))
    text = report(tmp_path)
    summary = text.split("### Summary")[1]
    # backdoor_strata − erm: −0.5, +0.5, −1.0 → mean −0.333, lower in 2 of 3; do(A): −2, −3, −1
    assert "| backdoor_strata | -0.333 (2/3) | -0.333 (2/3) | -2.000 (3/3) | +0.000 (0/3) |" in summary
    # the control pair, only over the seeds both have: +0.5, +0.5
    control = "| backdoor_strata − map_blind | strength-1.0 strata: more than deleting the map? | +0.500 (0/2) |"
    assert control in summary
    assert "backdoor_only − backdoor_gaussian" not in summary  # neither was run
    # 8 runs of 1 s each (the fabricated records' fit_seconds), one commit not recorded
    assert "Compute: 8 runs, 0 h 00 min of fit time in all (1–1 s per run;" in text
    assert "commits unrecorded." in text


def test_the_compute_line_sums_every_runs_fit_time():
    from causaltraj.eval.testbed import _compute_line

    runs = ((3000.4, "abcdef123"), (4000.0, None), (31.0, "x"))
    records = [{"fit": {"fit_seconds": s}, "commit": c} for s, c in runs]
    line = _compute_line(records)  # 7031 s = 1 h 57 min 11 s
    assert line.startswith("Compute: 3 runs, 1 h 57 min of fit time in all (31–4000 s per run;")
    assert "commits abcdef1, unrecorded, x." in line


def test_methods_about_the_map_are_skipped_for_a_host_that_reads_none():
    from causaltraj.eval.testbed import METHODS, applicable

    assert not applicable(METHODS["backdoor_strata"], "cslstm")
    assert not applicable(METHODS["map_blind"], "cslstm")  # it would be the plain CS-LSTM again
    assert applicable(METHODS["counterfactual_output"], "cslstm")
    assert all(applicable(METHODS[m], "pgp") for m in ("backdoor_strata", "map_blind", "tde"))


def _git(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *args], cwd=Path(testbed.__file__).parent, text=True, capture_output=True)


def _is_the_imported_commit(recorded: str | None) -> bool:
    """Whether ``recorded`` is this checkout's HEAD, or (when someone committed while the suite ran) an
    ancestor of HEAD that was HEAD when this test module was imported."""
    head = _git("rev-parse", "--short", "HEAD").stdout.strip() or None
    if recorded == head or recorded is None or head is None:
        return recorded == head
    # a commit made after import moved HEAD on; the recorded one must then be the commit just before
    # the first of those later commits
    later = _git("log", f"--since=@{int(_IMPORTED_AT)}", "--format=%h", f"{recorded}..HEAD").stdout.split()
    ahead = _git("rev-list", "--count", f"{recorded}..HEAD").stdout.strip()
    return _git("merge-base", "--is-ancestor", recorded, "HEAD").returncode == 0 and ahead == str(len(later))


def test_tde_alpha_curves_score_the_saved_weights_at_every_alpha(tmp_path):
    """α = the one validation chose reproduces the run's recorded test metric from its saved weights;
    α = 0 is the factual model, scored independently; a rerun reads the stored curve."""
    out = tmp_path / "tb"
    args = ["run", "--pair", "map_confounded", "--methods", "erm", "tde", "--seeds", "0", "--out", str(out), *TINY]
    assert main(args) == 0
    text = testbed.tde_alpha_curves(out)
    curve = json.loads((out / "map_confounded/tde/seed_0/tde_alpha.json").read_text())
    record = json.loads((out / "map_confounded/tde/seed_0/result.json").read_text())
    erm = json.loads((out / "map_confounded/erm/seed_0/result.json").read_text())
    # the run records the commit of the code it imported (git's own answer for this checkout), with
    # no environment variable set by whoever started it
    assert _is_the_imported_commit(record["commit"])
    chosen = curve["alphas"].index(record["fit"]["tde_alpha"])
    assert curve["scores"][chosen]["overall"] == pytest.approx(record["test"]["overall"]["minADE_1"], rel=1e-6)
    # trained factual-only from the same seed: at α = 0 the TDE wrapper is the plain host
    assert curve["scores"][0]["overall"] == pytest.approx(erm["test"]["overall"]["minADE_1"], rel=1e-6)
    assert "| tde | overall | 1 |" in text and "α = 1" in text
    stamp = (out / "map_confounded/tde/seed_0/tde_alpha.json").stat().st_mtime_ns
    testbed.tde_alpha_curves(out)
    assert (out / "map_confounded/tde/seed_0/tde_alpha.json").stat().st_mtime_ns == stamp


def test_a_stale_tde_alpha_curve_is_recomputed_when_the_weights_change(tmp_path):
    out = tmp_path / "tb"
    assert main(["run", "--pair", "map_confounded", "--methods", "tde", "--seeds", "0", "--out", str(out), *TINY]) == 0
    testbed.tde_alpha_curves(out, alphas=(0.0, 1.0))
    cache = out / "map_confounded/tde/seed_0/tde_alpha.json"
    curve = json.loads(cache.read_text())
    curve["scores"][1]["overall"] = -1.0  # a value no model can give
    cache.write_text(json.dumps(curve))
    assert "-1.000" in testbed.tde_alpha_curves(out, alphas=(0.0, 1.0))  # same weights: the stored curve
    weights = out / "map_confounded/tde/seed_0/model.pt"
    weights.write_bytes(weights.read_bytes())  # rewritten (newer than the curve), same bytes: still valid
    assert "-1.000" in testbed.tde_alpha_curves(out, alphas=(0.0, 1.0))
    model = testbed.build_model(testbed.METHODS["tde"], TestbedSize(hidden_dim=8))
    from causaltraj.io import save_checked

    save_checked(model.state_dict(), weights)  # other weights, as a rerun of the cell leaves
    assert "-1.000" not in testbed.tde_alpha_curves(out, alphas=(0.0, 1.0))
