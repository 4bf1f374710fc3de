"""What a run was trained and tested with, so that a finished or interrupted run is reused only for
the same settings.

``causaltraj sweep`` keys its runs by folder (``OUT/<config>/<axis value>/seed<k>``). Without a
check, the same command with another learning rate, or after a config's weight decay was changed,
would find the old folder's ``result.json`` and report the old run as the new one. So each run
stores its :func:`run_settings` (in ``settings.json`` when it starts, and in its record when it
ends), and a later call that asks for other settings is refused, naming the first one that
differs (:func:`settings_difference`).

The settings are the config files' parsed content (so comments and layout do not count) and the
command-line overrides, as ``key → value`` with ``init_args`` dropped from the keys (``--model.
init_args.optimizer.init_args.lr`` and ``--model.optimizer.lr`` are one setting). Two kinds of
option are not settings and may change between calls:

* locations (:func:`is_location`): where the data or outputs are, which differs between machines
  holding the same data (``--data.root``, ``--data.cache_root``, ``--data.predict_file``, cache
  folders);
* the training budget and console output (:data:`BUDGET_KEYS`): a resumed run may be given more
  epochs or time.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from causaltraj.io_files import read_json_object

#: last parts of an option's key that name a location, besides any ending in ``root`` or ``_dir``
LOCATION_KEYS = frozenset({"predict_file", "dirpath"})
#: trainer options a later call may change: the budget (a resumed fit may train longer) and output
BUDGET_KEYS = frozenset(
    {
        "trainer.max_epochs",
        "trainer.max_time",
        "trainer.max_steps",
        "trainer.enable_progress_bar",
        "trainer.enable_model_summary",
    }
)
#: the file beside a run's checkpoints that holds its settings from the moment it starts
SETTINGS_FILE = "settings.json"


def setting_key(option: str) -> str:
    """``--model.init_args.optimizer.init_args.lr`` → ``model.optimizer.lr``."""
    return ".".join(part for part in option.lstrip("-").split(".") if part != "init_args")


def parse_overrides(overrides: Sequence[str]) -> dict[str, str]:
    """LightningCLI overrides (``--key=value``, ``--key value``, or a bare ``--flag``) → ``{key:
    value}`` (``""`` for a bare flag); the last one of a key wins, as on the command line."""
    out: dict[str, str] = {}
    items = list(overrides)
    i = 0
    while i < len(items):
        item = items[i]
        if not item.startswith("--"):
            raise ValueError(f"override {item!r}: expected --KEY=VALUE or --KEY VALUE")
        key, sep, value = item.partition("=")
        if not sep:
            if i + 1 < len(items) and not items[i + 1].startswith("--"):
                value = items[i + 1]
                i += 1
        out[setting_key(key)] = value
        i += 1
    return out


def is_location(key: str) -> bool:
    """Whether the option ``key`` (dotted) names where something is (``data.root``,
    ``data.cache_root``, ``trainer.default_root_dir``, ``data.predict_file``), not what is run."""
    last = key.rsplit(".", 1)[-1]
    return last.endswith("root") or last.endswith("_dir") or last in LOCATION_KEYS


def _is_setting(key: str) -> bool:
    return not is_location(key) and key not in BUDGET_KEYS


def run_settings(
    configs: Sequence[str | os.PathLike], overrides: Sequence[str], test_overrides: Sequence[str] = ()
) -> dict[str, Any]:
    """The settings of a run of ``configs`` (merged in order) with ``overrides`` for training and
    testing and ``test_overrides`` for the test only: plain JSON values.

    Raises ``ValueError`` naming a config file that is not a YAML mapping."""
    import yaml

    parsed = []
    for config in configs:
        try:
            content = yaml.safe_load(Path(config).read_text())
        except yaml.YAMLError as err:
            raise ValueError(f"{config}: not a YAML config: {err}") from err
        if not isinstance(content, dict):
            raise ValueError(f"{config}: not a YAML config (a mapping of options): holds a {type(content).__name__}")
        parsed.append(_drop_locations(content))
    return {
        "configs": parsed,
        "overrides": {k: v for k, v in parse_overrides(overrides).items() if _is_setting(k)},
        "test_overrides": {k: v for k, v in parse_overrides(test_overrides).items() if _is_setting(k)},
    }


def _drop_locations(value: Any, where: str = "") -> Any:
    """A parsed config without its location and budget options (as :func:`run_settings` drops them
    from the overrides)."""
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            path = setting_key(f"{where}.{key}" if where else str(key))
            # `setting_key` drops `init_args` from the path, so its contents are judged by their
            # own keys below the owner's path
            if _is_setting(path):
                out[key] = _drop_locations(item, path)
        return out
    if isinstance(value, list):
        return [_drop_locations(item, where) for item in value]
    return value


def settings_difference(saved: Any, wanted: Any, where: str = "", saved_only: bool = False) -> str | None:
    """The first setting (dotted path) where ``saved`` and ``wanted`` differ, as ``"path: saved vs
    wanted"``, or ``None`` when they agree. A key on one side only is a difference (``<unset>`` on
    the other), unless ``saved_only``: then only the keys of ``saved`` are compared (e.g. a
    checkpoint's hyperparameters, which do not name an argument added to a class after it was
    trained). Lists and tuples compare alike."""
    return next(settings_differences(saved, wanted, where, saved_only), None)


def settings_differences(saved: Any, wanted: Any, where: str = "", saved_only: bool = False) -> Iterator[str]:
    """Every setting where ``saved`` and ``wanted`` differ, in the order and form of
    :func:`settings_difference` (lazily: that function stops at the first)."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        keys = sorted(saved, key=str) if saved_only else sorted(set(saved) | set(wanted), key=str)
        for key in keys:
            inner = f"{where}.{key}" if where else str(key)
            if not saved_only and (key not in saved or key not in wanted):
                left = repr(saved[key]) if key in saved else "<unset>"
                right = repr(wanted[key]) if key in wanted else "<unset>"
                yield f"{inner}: {left} vs {right}"
                continue
            yield from settings_differences(saved.get(key), wanted.get(key), inner, saved_only)
        return
    if isinstance(saved, (list, tuple)) and isinstance(wanted, (list, tuple)):
        if len(saved) == len(wanted) and not saved_only:
            for i, (a, b) in enumerate(zip(saved, wanted)):
                yield from settings_differences(a, b, f"{where}[{i}]")
            return
        saved, wanted = list(saved), list(wanted)
    if _as_value(saved) != _as_value(wanted):
        yield f"{where}: {saved!r} vs {wanted!r}"


def _as_value(value: Any) -> Any:
    """An override's text as the value it stands for, so that ``2e-3`` and ``0.002``, or ``[1,2]``
    and ``[1, 2]``, are one setting; anything else as it is."""
    if not isinstance(value, str):
        return value
    try:
        return float(value)
    except ValueError:
        pass
    import yaml

    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        return value
    return parsed if isinstance(parsed, (list, dict, bool, int, float)) or parsed is None else value


def saved_settings(folder: str | os.PathLike) -> tuple[dict[str, Any] | None, Path | None]:
    """The settings a run folder was started (or finished) with, and the file they came from: its
    ``settings.json``, else the ``settings`` of its records — a sweep's ``result.json`` or a
    protocol's ``results/*.json`` — (records restored without the folder's other files);
    ``(None, None)`` for a new folder or a run from before settings were kept (it cannot be
    checked). A damaged file is a ``ValueError`` naming it, and so are a protocol folder's records
    that disagree on their settings (one run's conditions share one set)."""
    from causaltraj.experiment.record import RunRecord

    folder = Path(folder)
    started = folder / SETTINGS_FILE
    if started.is_file():
        return read_json_object(started, "a run's settings"), started
    found: tuple[dict[str, Any], Path] | None = None
    for record in [folder / "result.json", *sorted(folder.glob("results/*.json"))]:
        if not record.is_file():
            continue
        settings = RunRecord.load(record).settings
        if settings is None:
            continue
        if found is None:
            found = settings, record
        elif differs := settings_difference(found[0], settings):
            raise ValueError(
                f"{record}: its settings differ from {found[1].name}'s ({differs}); the records of one "
                "run folder are made with one set of settings"
            )
    return found if found is not None else (None, None)


def holds_results(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` holds anything a later call would reuse: a record (a sweep's
    ``result.json``, a protocol's ``results/*.json``) or a checkpoint to resume from. A folder whose
    run failed before its first checkpoint holds nothing, and its settings may be replaced."""
    folder = Path(folder)
    return (
        (folder / "result.json").is_file()
        or any(folder.glob("results/*.json"))
        or any(folder.glob("checkpoints/*.ckpt"))
    )


def check_reusable(folder: str | os.PathLike, wanted: dict[str, Any]) -> None:
    """Raise :class:`~causaltraj.errors.SettingsMismatchError` (a ``ValueError``) when the run in
    ``folder`` was started with other settings than ``wanted`` (what this call would train and
    test), naming the folder and the first setting that differs; a new folder, or one whose
    settings agree, passes."""
    from causaltraj.errors import SettingsMismatchError

    saved, source = saved_settings(folder)
    if saved is None or (source is not None and source.name == SETTINGS_FILE and not holds_results(folder)):
        return  # nothing to reuse: a run that failed before its first checkpoint starts afresh
    differs = settings_difference(saved, wanted)
    if differs:
        raise SettingsMismatchError(
            f"{folder}: this run was made with other settings ({source.name if source else '?'}) — "
            f"{differs} (saved vs asked for now). Its results would be reported as this call's: give "
            "another --out, or remove the folder to run it again"
        )


def keep_settings(folder: str | os.PathLike, settings: dict[str, Any]) -> dict[str, Any] | None:
    """Write ``folder/settings.json`` (atomically): the settings a run starts with, and return the
    folder's settings (these, or those of the file kept).
    An existing file is kept while the folder holds results or checkpoints (:func:`holds_results`) —
    they were made with it — and replaced otherwise (a start that failed). A folder that holds results
    or checkpoints but no settings (a run begun before settings were kept, now resumed) is not
    stamped: what it was begun with is unknown, so ``None`` is returned and its record holds no
    settings either, as records from before settings were kept hold none."""
    import json

    from causaltraj.io_files import atomic_write_bytes

    path = Path(folder) / SETTINGS_FILE
    if holds_results(folder):
        # the file's own values (a call may spell one value otherwise: 2e-3 for 0.002)
        return read_json_object(path, "a run's settings") if path.is_file() else None
    Path(folder).mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(settings, indent=1, sort_keys=True).encode())
    return settings
