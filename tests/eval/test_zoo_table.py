"""``causaltraj zoo``: the per-model table of a sweep folder, against values computed here."""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from causaltraj.eval.zoo_table import complete_seed_means, main, zoo_table
from causaltraj.experiment import RunRecord
from causaltraj.experiment.record import load_records

SCENES = ("eth", "hotel", "univ")


def _record(out: Path, config: str, scene: str, seed: int, ade: float, **fields) -> RunRecord:
    folder = out / config / scene / f"seed{seed}"
    record = RunRecord(
        config, f"/configs/{config}.yaml", seed, axis=scene, folder=str(folder), metrics={"minADE_20": ade}, **fields
    )
    record.save(folder / "result.json")
    return record


def _folder(tmp_path: Path) -> tuple[Path, dict[tuple[int, str], float]]:
    """gru: seeds 0-2 on every scene, seed 3 on two of three; gru_causal on gru's weights (seeds 0-2)."""
    out = tmp_path / "zoo"
    values = {}
    for seed in range(4):
        for i, scene in enumerate(SCENES):
            if seed == 3 and scene == "univ":
                continue  # an unfinished split: seed 3 must not enter the mean
            values[seed, scene] = 0.2 + 0.01 * seed + 0.1 * i
            _record(
                out,
                "gru",
                scene,
                seed,
                values[seed, scene],
                epochs=40 + seed,
                best_epoch=29 + seed,
                fit_seconds=600.0,
                params=12_345,
            )
            if seed < 3:
                # the plug-in lowers the error in two seeds of three and raises it in one
                delta = -0.02 if seed < 2 else 0.01
                _record(
                    out,
                    "gru_causal",
                    scene,
                    seed,
                    values[seed, scene] + delta,
                    epochs=40 + seed,
                    best_epoch=29 + seed,
                    fit_seconds=5.0,
                    params=12_345,
                    weights_from=str(out / "gru" / scene / f"seed{seed}"),
                    tde_alpha=0.5,
                )
    return out, values


def test_the_table_averages_complete_seeds_only(tmp_path):
    out, values = _folder(tmp_path)
    records = [RunRecord.load(p) for p in sorted(out.glob("*/*/seed*/result.json"))]
    gru = [r for r in records if r.config.endswith("/gru.yaml")]
    per_seed = [statistics.mean(values[s, scene] for scene in SCENES) for s in range(3)]
    assert complete_seed_means(gru, SCENES, "minADE_20") == pytest.approx(per_seed)
    text = zoo_table(records, ["minADE_20"])
    row = next(line for line in text.splitlines() if line.startswith("| gru |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    expected = f"{statistics.mean(per_seed):.3f} ± {statistics.stdev(per_seed):.3f}"
    # 3 complete seeds; 11 runs of the 12 that 4 seeds × 3 scenes make; epochs over all 11 runs
    assert cells[:4] == ["gru", "3", "11 of 12", expected]
    trained = [40 + s for (s, _scene) in values]
    best = [30 + s for (s, _scene) in values]  # best_epoch counted from 1
    assert cells[4] == "12 k"
    assert cells[5] == f"{statistics.mean(trained):.0f} ({statistics.mean(best):.0f})"
    assert cells[6] == "10.0" and cells[7] == "–"
    causal = next(line for line in text.splitlines() if line.startswith("| gru_causal |"))
    assert "gru (α = 0.50)" in causal and "| – | – |" in causal  # reused weights: no epochs or fit time of its own
    # the paired differences: 9 pairs (3 seeds × 3 scenes), the plug-in lower in 6
    pair = next(line for line in text.splitlines() if line.startswith("| gru_causal − gru |"))
    assert "| 9 |" in pair and "| 6 / 9 |" in pair


def test_the_command_writes_the_table_and_names_bad_requests(tmp_path, capsys):
    out, _ = _folder(tmp_path)
    md = tmp_path / "zoo.md"
    assert main([str(out), "--metrics", "minADE_20", "--configs", "gru", "--out", str(md)]) == 0
    text = md.read_text()
    assert "| gru |" in text and "gru_causal" not in text
    with pytest.raises(SystemExit):
        main([str(out), "--metrics", "minFDE_20"])
    assert "no run reports ['minFDE_20']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(tmp_path / "missing"), "--metrics", "minADE_20"])
    assert "no such folder" in capsys.readouterr().err


def test_the_split_rows_cover_unfinished_seeds(tmp_path, capsys):
    out, values = _folder(tmp_path)
    assert main([str(out), "--metrics", "minADE_20", "--configs", "gru", "--splits"]) == 0
    text = capsys.readouterr().out.split("Per split")[1]
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| gru |")}
    # univ: seeds 0-2 only; eth: seeds 0-3 (seed 3 is missing univ, so the model row leaves it out)
    univ = [values[s, "univ"] for s in range(3)]
    eth = [values[s, "eth"] for s in range(4)]
    assert f"{statistics.mean(univ):.3f} ± {statistics.stdev(univ):.3f}" in rows["univ"]
    assert "| 0 1 2 3 |" in rows["eth"] and f"{statistics.mean(eth):.3f} ± {statistics.stdev(eth):.3f}" in rows["eth"]
    # --seeds keeps those seeds' runs only
    assert main([str(out), "--metrics", "minADE_20", "--configs", "gru", "--splits", "--seeds", "1", "3"]) == 0
    text = capsys.readouterr().out.split("Per split")[1]
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| gru |")}
    assert "| 1 |" in rows["univ"] and f"{values[1, 'univ']:.3f}" in rows["univ"] and "| 1 3 |" in rows["eth"]
    with pytest.raises(SystemExit):
        main([str(out), "--metrics", "minADE_20", "--seeds", "7"])
    assert "of the seeds asked for" in capsys.readouterr().err


def test_the_counterfactuals_removal_on_validation_is_tabulated(tmp_path, capsys):
    out, _ = _folder(tmp_path)
    assert "removal on validation" not in zoo_table(
        load_records(sorted(out.glob("*/*/seed*/result.json"))), ["minADE_20"]
    )
    curves = {  # two runs of the TDE wrapper: the error grows with α in one, dips at α = 0.5 in the other
        0: {"0": 0.30, "0.5": 0.32, "1": 0.40},
        1: {"0": 0.20, "0.5": 0.19, "1": 0.26},
    }
    for seed, scores in curves.items():
        alpha = min(scores, key=lambda a: (scores[a], float(a)))
        _record(
            tmp_path / "tde",
            "gru_causal",
            "eth",
            seed,
            0.3,
            weights_from="x/gru/eth/seed0",
            tde_alpha=float(alpha),
            tde_scores=scores,
        )
    assert main([str(tmp_path / "tde"), "--metrics", "minADE_20"]) == 0
    section = capsys.readouterr().out.split("removal on validation")[1]
    row = next(line for line in section.splitlines() if line.startswith("| gru_causal |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # α = 0: mean 0.25; changes ((0.32 − 0.30) + (0.19 − 0.20)) / 2 = +0.005 and
    # ((0.40 − 0.30) + (0.26 − 0.20)) / 2 = +0.080
    assert cells == ["gru_causal", "2", "0.250", "+0.005", "+0.080", "1 of 2"]
    # a record calibrated over other candidates cannot share the columns
    _record(
        tmp_path / "tde",
        "gru_causal",
        "hotel",
        0,
        0.3,
        weights_from="x/gru/hotel/seed0",
        tde_alpha=0.0,
        tde_scores={"0": 0.3, "0.25": 0.4},
    )
    with pytest.raises(SystemExit):
        main([str(tmp_path / "tde"), "--metrics", "minADE_20"])
    assert "calibrated over α ['0', '0.25']" in capsys.readouterr().err


def test_pairs_beyond_the_plug_in_twins_are_compared_run_by_run(tmp_path, capsys):
    out, _ = _folder(tmp_path)
    assert main([str(out), "--metrics", "minADE_20", "--pairs", "gru_causal:gru", "gru:gru_causal"]) == 0
    text = capsys.readouterr().out
    # the reversed pair: gru is higher in the 6 of 9 pairs where the plug-in was lower
    reverse = next(line for line in text.splitlines() if line.startswith("| gru − gru_causal |"))
    assert "| 9 |" in reverse and "| 3 / 9 |" in reverse
    assert sum(line.startswith("| gru_causal − gru |") for line in text.splitlines()) == 1  # given twice, once
    with pytest.raises(SystemExit):
        main([str(out), "--metrics", "minADE_20", "--pairs", "gru"])
    assert "argument --pairs: expected BASE:OTHER, two config names (file stems), got 'gru'" in capsys.readouterr().err


def test_a_refit_row_names_its_host_and_the_mean_refit_epoch(tmp_path):
    out, values = _folder(tmp_path)
    for seed, epoch in ((0, 4), (1, 7)):
        for scene in SCENES:
            _record(
                out,
                "gru_rescored",
                scene,
                seed,
                values[seed, scene],
                weights_from=str(out / "gru" / scene / f"seed{seed}"),
                rescore_epoch=epoch,
                rescore_scores=[0.5] * epoch + [0.4 - 0.01 * seed] + [0.45] * (20 - epoch),
            )
    records = [RunRecord.load(p) for p in sorted(out.glob("*/*/seed*/result.json"))]
    row = next(line for line in zoo_table(records, ["minADE_20"]).splitlines() if line.startswith("| gru_rescored |"))
    assert row.rstrip().endswith("| gru (refit epoch 5.5) |")
    # validation minADE_1 0.5 as trained in all six runs, 0.40 / 0.39 after: mean change −0.105
    lines = zoo_table(records, ["minADE_20"]).splitlines()
    refit = next(line for line in lines if line.startswith("| gru_rescored | 6 |"))
    assert refit == "| gru_rescored | 6 | 0.500 | 0.395 | -0.105 | 5.5 | 6 of 6 |"
