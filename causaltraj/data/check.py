"""``causaltraj data check DATASET FOLDER``: what a dataset folder lacks, against the layout its reader
expects; and the short error the readers raise when a dataset is missing or misplaced.

Each dataset has a page, ``docs/data/<dataset>.md`` (where to get it, its licence, the layout); the
layouts here are the same ones, in the short form the error messages print. Plain Python (no torch),
so ``causaltraj data check`` answers in a fraction of a second.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from causaltraj.errors import UserError
from causaltraj.tool_args import ToolParser

ETHUCY_SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
NUSCENES_LOCATIONS = ("boston-seaport", "singapore-hollandvillage", "singapore-onenorth", "singapore-queenstown")
#: the tables the nuScenes reader opens (``causaltraj.data.nuscenes.extract.TABLES`` is this tuple)
NUSCENES_TABLES = (
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
)
#: the ApolloScape files that the shipped configs hold out (validation and test sequences)
APOLLO_CONFIG_FILES = (
    "result_9049_3_frame.txt",
    "result_9055_10_frame.txt",
    "result_9055_4_frame.txt",
    "result_9055_8_frame.txt",
    "result_9063_3_frame.txt",
    "result_9050_2_frame.txt",
    "result_9050_4_frame.txt",
    "result_9054_2_frame.txt",
    "result_9058_5_frame.txt",
    "result_9059_8_frame.txt",
    "result_9063_13_frame.txt",
)


#: prefix of a problem that does not stop the shipped configs from running
OPTIONAL = "optional: "


class DataNotFoundError(UserError, FileNotFoundError):
    """A dataset folder is missing or laid out differently from what its reader expects; the message
    names what is missing, the expected layout, the check command and the dataset's page."""


@dataclass(frozen=True)
class Layout:
    """What one dataset's folder must hold.

    Attributes:
        title: the dataset's name for messages.
        tree: the expected layout, one line per entry, ``FOLDER`` standing for the checked folder.
        configs: how the shipped configs are pointed at the folder.
        check: ``check(folder) -> problems`` (empty when the folder is complete).
    """

    title: str
    tree: str
    configs: str
    check: Callable[[Path], list[str]]

    def page(self, key: str) -> str:
        return f"docs/data/{key}.md"


def _columns(path: Path, expected: int, what: str) -> list[str]:
    """A problem if the first non-empty line of ``path`` has fewer than ``expected`` fields."""
    try:
        with path.open(encoding="utf-8-sig", errors="replace") as fh:
            line = next((raw for raw in fh if raw.strip()), "")
    except OSError as err:
        return [f"{path}: cannot be read ({err})"]
    if len(line.split()) < expected:
        return [f"{path}: first row has {len(line.split())} fields, {what} has {expected}"]
    return []


def _check_ethucy(folder: Path) -> list[str]:
    problems = []
    for scene in ETHUCY_SCENES:
        for split in ("train", "val", "test"):
            sub = folder / scene / split
            if not sub.is_dir():
                problems.append(f"{scene}/{split}/ is missing")
            elif not (files := sorted(sub.glob("*.txt"))):
                problems.append(f"{scene}/{split}/ has no *.txt file")
            elif split == "test":
                problems += _columns(files[0], 4, "an ETH/UCY row (frame ped_id x y)")
    return problems


def _check_apolloscape(folder: Path) -> list[str]:
    train = folder / "prediction_train"
    if not train.is_dir():
        return ["prediction_train/ is missing"]
    files = sorted(train.glob("*.txt"))
    if not files:
        return ["prediction_train/ has no *.txt sequence file"]
    problems = _columns(
        files[0], 10, "an ApolloScape row (frame_id object_id object_type x y z length width height heading)"
    )
    held_out = [f for f in APOLLO_CONFIG_FILES if not (train / f).is_file()]
    if held_out:
        problems.append(
            f"prediction_train/ lacks {len(held_out)} of the 11 validation/test files the configs "
            f"name (e.g. {held_out[0]}); set data.val_files / data.test_files for another split"
        )
    if not (folder / "prediction_test" / "prediction_test.txt").is_file():
        problems.append(
            f"{OPTIONAL}prediction_test/prediction_test.txt is missing (needed by `causaltraj predict` only)"
        )
    return problems


def _check_ngsim(folder: Path) -> list[str]:
    patterns = ("*.csv", "trajectories-*.txt", "*.parquet", "*.mat")
    problems = []
    if not any(next(folder.glob(p), None) for p in patterns):
        nested = sorted({str(h.parent.relative_to(folder)) for p in patterns for h in folder.glob(f"*/{p}")})
        hint = f"; tables found in {', '.join(f'{n}/' for n in nested)}: pass that folder" if nested else ""
        problems.append(
            "no NGSIM table in the folder itself (official *.csv, trajectories-*.txt, tidy *.parquet "
            f"or CS-LSTM *.mat){hint}"
        )
    geometry = folder / "roadway_geometry"
    if not geometry.is_dir() or not next(geometry.glob("*.txt"), None):
        problems.append(
            f"{OPTIONAL}roadway_geometry/*.txt is missing (lane centre lines: only needed with a map, data.geometry)"
        )
    if not (folder / "i80_emd_reconstructed_carfollowing" / "df.parquet").is_file():
        problems.append(
            f"{OPTIONAL}i80_emd_reconstructed_carfollowing/df.parquet is missing (only needed by configs/ngsim_i80)"
        )
    return problems


def _check_highd(folder: Path) -> list[str]:
    data = folder / "data" if (folder / "data").is_dir() else folder
    tracks = sorted(data.glob("*_tracks.csv"))
    if not tracks:
        return ["data/ has no XX_tracks.csv file"]
    problems = []
    for t in tracks:
        stem = t.name[: -len("_tracks.csv")]
        missing = [n for n in (f"{stem}_tracksMeta.csv", f"{stem}_recordingMeta.csv") if not (data / n).is_file()]
        if missing:
            problems.append(f"{t.name} has no {' / '.join(missing)} beside it")
    return problems


def _check_mocad(folder: Path) -> list[str]:
    return [
        f"{name} is missing" for name in ("TrainSet.mat", "ValSet.mat", "TestSet.mat") if not (folder / name).is_file()
    ]


def _check_nuscenes(folder: Path, version: str = "v1.0-trainval") -> list[str]:
    problems = []
    tables = folder / version
    if not tables.is_dir():
        problems.append(f"{version}/ (the metadata tables) is missing")
    else:
        missing = [t for t in NUSCENES_TABLES if not (tables / f"{t}.json").is_file()]
        if missing:
            problems.append(f"{version}/ lacks {', '.join(f'{t}.json' for t in missing)}")
    missing = [loc for loc in NUSCENES_LOCATIONS if not (folder / "maps" / "expansion" / f"{loc}.json").is_file()]
    if missing:
        problems.append(f"maps/expansion/ lacks {', '.join(f'{m}.json' for m in missing)} (map expansion download)")
    if not (folder / "maps" / "prediction" / "prediction_scenes.json").is_file():
        problems.append(
            "maps/prediction/prediction_scenes.json is missing (the prediction challenge split, in the "
            "map expansion download)"
        )
    return problems


def _check_argoverse2(folder: Path) -> list[str]:
    problems = []
    for split in ("train", "val", "test"):
        optional = OPTIONAL if split == "test" else ""
        sub = folder / split
        if not sub.is_dir():
            needed = " (needed by `causaltraj predict` only)" if optional else ""
            problems.append(f"{optional}{split}/ is missing{needed}")
            continue
        first = next((p for p in sorted(sub.iterdir()) if p.is_dir()), None)
        if first is None:
            problems.append(f"{optional}{split}/ holds no <scenario_id>/ folder")
            continue
        missing = [
            n
            for n in (f"scenario_{first.name}.parquet", f"log_map_archive_{first.name}.json")
            if not (first / n).is_file()
        ]
        if missing:
            problems.append(f"{optional}{split}/{first.name}/ lacks {', '.join(missing)}")
    return problems


LAYOUTS: dict[str, Layout] = {
    "ethucy": Layout(
        "ETH/UCY",
        "FOLDER/{eth,hotel,univ,zara1,zara2}/{train,val,test}/*.txt   rows: frame ped_id x y (tab-separated, metres)",
        "--data.root FOLDER (configs/ethucy/*.yaml expect data/ethucy)",
        _check_ethucy,
    ),
    "apolloscape": Layout(
        "ApolloScape trajectory",
        "FOLDER/prediction_train/result_*_frame.txt   rows: frame_id object_id object_type x y z length width "
        "height heading\nFOLDER/prediction_test/prediction_test.txt   (for predict)",
        "--data.root FOLDER/prediction_train --data.predict_file FOLDER/prediction_test/prediction_test.txt "
        "(configs/apolloscape/*.yaml expect data/apolloscape)",
        _check_apolloscape,
    ),
    "ngsim": Layout(
        "NGSIM",
        "FOLDER/*.csv | trajectories-*.txt | *.parquet | *.mat   the vehicle trajectory tables\n"
        "FOLDER/roadway_geometry/*.txt   lane centre lines (optional)\n"
        "FOLDER/i80_emd_reconstructed_carfollowing/df.parquet   (configs/ngsim_i80 only)",
        "--data.files '[FOLDER]' (configs/ngsim/*.yaml expect data/ngsim)",
        _check_ngsim,
    ),
    "highd": Layout(
        "HighD",
        "FOLDER/data/XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv   for each recording XX",
        "--data.files '[FOLDER/data]' (configs/highd/*.yaml expect data/highD/data)",
        _check_highd,
    ),
    "mocad": Layout(
        "MoCAD",
        "FOLDER/TrainSet.mat, ValSet.mat, TestSet.mat   CS-LSTM layout (traj, tracks)",
        "--data.files '[FOLDER/TrainSet.mat, FOLDER/ValSet.mat, FOLDER/TestSet.mat]' (configs/mocad/*.yaml "
        "expect data/mocad)",
        _check_mocad,
    ),
    "nuscenes": Layout(
        "nuScenes",
        "FOLDER/v1.0-trainval/{category,attribute,...,sample_annotation,map}.json   metadata tables\n"
        "FOLDER/maps/expansion/<location>.json   map expansion (4 locations)\n"
        "FOLDER/maps/prediction/prediction_scenes.json   prediction challenge split",
        "--data.dataroot FOLDER (configs/nuscenes/*.yaml expect /data/sets/nuscenes)",
        _check_nuscenes,
    ),
    "argoverse2": Layout(
        "Argoverse 2 motion forecasting",
        "FOLDER/{train,val,test}/<scenario_id>/scenario_<scenario_id>.parquet, log_map_archive_<scenario_id>.json",
        "--data.root FOLDER (configs/argoverse2/*.yaml expect data/argoverse2)",
        _check_argoverse2,
    ),
}


def check(dataset: str, folder: str | Path) -> list[str]:
    """The problems of ``folder`` as a ``dataset`` folder (empty: complete)."""
    if dataset not in LAYOUTS:
        raise UserError(f"unknown dataset {dataset!r}; one of {', '.join(LAYOUTS)}")
    folder = Path(folder)
    if not folder.is_dir():
        return [f"{folder} is not a folder"]
    return LAYOUTS[dataset].check(folder)


def data_not_found(dataset: str, problem: str, cls: type[Exception] = DataNotFoundError) -> Exception:
    """The short error a reader raises for a missing or misplaced ``dataset``: ``problem``, the
    expected layout, the command that checks a folder and the dataset's page (no traceback is
    printed for it by the console script)."""
    layout = LAYOUTS[dataset]
    tree = "\n".join(f"  {line}" for line in layout.tree.splitlines())
    return cls(
        f"{layout.title} data not found: {problem}\nExpected layout:\n{tree}\n"
        f"Check a folder with `causaltraj data check {dataset} FOLDER`; where to get the data, its "
        f"licence and how to point the configs at it: {layout.page(dataset)}"
    )


def main(argv: Sequence[str]) -> int:
    parser = ToolParser(
        prog="causaltraj data",
        description="Check a dataset folder against the layout its reader expects (docs/data/<dataset>.md).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    chk = sub.add_parser("check", help="say what FOLDER lacks", allow_abbrev=False)
    chk.add_argument("dataset", choices=sorted(LAYOUTS))
    chk.add_argument("folder")
    sub.add_parser("list", help="the datasets, their pages and expected layouts")
    args = parser.parse_args(list(argv))
    if args.command == "list":
        for key, layout in LAYOUTS.items():
            print(
                f"{key}: {layout.title} — {layout.page(key)}\n"
                + "\n".join(f"  {line}" for line in layout.tree.splitlines())
            )
        return 0
    layout = LAYOUTS[args.dataset]
    problems = check(args.dataset, args.folder)
    required = [p for p in problems if not p.startswith(OPTIONAL)]
    if not required:
        print(
            f"{layout.title}: {args.folder} has the expected layout. Point the configs at it with "
            f"{layout.configs.replace('FOLDER', args.folder)}"
        )
        for p in problems:
            print(f"  - {p}")
        return 0
    print(f"{layout.title}: {args.folder} is incomplete:")
    print("\n".join(f"  - {p}" for p in problems))
    print("Expected layout:\n" + "\n".join(f"  {line}" for line in layout.tree.splitlines()))
    print(f"See {layout.page(args.dataset)}")
    return 1
