"""Which groups are in which fold, which classes too few groups hold, and the logs' rate.

A class whose segments lie in fewer groups than there are folds is tested by only some folds,
and when all its groups sit in one fold, that fold's training part has none of it. `dataset
create` names every such class in a warning recorded with the version; `undertested_classes`
gives them to training, which can score the split with those classes marked untestable.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import pandas as pd

from terrainlog.datasets.model import ClassGroup, DatasetVersion, GroupFold

if TYPE_CHECKING:
    from terrainlog.datasets.load import Dataset

__all__ = [
    "class_groups",
    "few_group_classes",
    "few_group_warnings",
    "group_folds",
    "group_noun",
    "rate_of_logs",
    "undertested_classes",
]

RUN, SEGMENT = "run", "segment"
NAMES_SHOWN = 5
RATE_DIGITS = 9  # rates equal to 9 significant digits are one rate
ALLOW_UNTESTABLE = "--allow-untestable"  # train's option that scores such a split anyway


def group_noun(split_by: str) -> tuple[str, str]:
    """What one group of the split is called, singular and plural: run/runs, user/users."""
    word = split_by.removeprefix("meta.")
    return word, f"{word}s"


def group_folds(frame: pd.DataFrame, split_by: str) -> tuple[GroupFold, ...]:
    """Every group of the index with its fold, shown name and segments; none for a
    window-wise split (every segment its own group)."""
    if split_by == SEGMENT or frame.empty:
        return ()
    names = frame["log_name"] if split_by == RUN else frame["group"]
    table = (
        frame.assign(shown=names)
        .groupby("group", sort=True)
        .agg(shown=("shown", "first"), fold=("fold", "first"), segments=("segment_id", "size"))
    )
    return tuple(
        GroupFold(str(group), str(shown), int(fold), int(segments))
        for group, shown, fold, segments in table.itertuples()
    )


def class_groups(frame: pd.DataFrame, split_by: str) -> tuple[ClassGroup, ...]:
    """The groups every class has segments in, with how many; none for a window-wise split."""
    if split_by == SEGMENT or frame.empty:
        return ()
    sizes = frame.groupby(["label", "group"], sort=True).size().reset_index(name="n")
    rows = sizes.itertuples(index=False)
    return tuple(ClassGroup(str(label), str(group), int(n)) for label, group, n in rows)


def few_group_classes(
    labels: Sequence[str], groups: Sequence[str], folds: int
) -> dict[str, list[str]]:
    """{class: its groups, sorted} for every class in fewer groups than `folds` (no class
    when there is no split, `folds` 1)."""
    held: dict[str, set[str]] = {}
    for label, group in zip(labels, groups, strict=True):
        held.setdefault(str(label), set()).add(str(group))
    if folds <= 1:
        return {}
    return {label: sorted(g) for label, g in sorted(held.items()) if len(g) < folds}


def undertested_classes(source: DatasetVersion | Dataset) -> dict[str, list[str]]:
    """{class: its groups} for every class of the version in fewer groups than folds. The
    groups are values of `Dataset.groups` (log ids for `--split run`; `version.group_name`
    gives a run's name). A version recorded before class groups were (class_groups None)
    gives {}; pass its loaded `Dataset` to compute them from its arrays."""
    if not isinstance(source, DatasetVersion):
        return few_group_classes(
            source.labels.tolist(), source.groups.tolist(), source.info.spec.folds
        )
    if source.class_groups is None:
        return {}
    pairs = [(item.label, item.group) for item in source.class_groups]
    return few_group_classes([p[0] for p in pairs], [p[1] for p in pairs], source.spec.folds)


def few_group_warnings(frame: pd.DataFrame, split_by: str, folds: int) -> list[str]:
    """One warning per class in fewer groups than folds, naming its groups and what the
    split can do with it."""
    few = few_group_classes(frame["label"].tolist(), frame["group"].tolist(), folds)
    if not few:
        return []
    fold_of = dict(zip(frame["group"], frame["fold"], strict=True))
    shown = _shown_names(frame, split_by)
    one, many = group_noun(split_by)
    out = []
    for label, groups in few.items():
        in_folds = sorted({int(fold_of[g]) for g in groups})
        names = _listed([shown[g] for g in groups])
        what = f"{len(groups)} {one if len(groups) == 1 else many} ({names})"
        if len(in_folds) == 1:
            effect = (
                f"fold {in_folds[0]} tests it without training on it; no other fold tests it; "
                f"`terrainlog train` refuses this split unless given {ALLOW_UNTESTABLE} (the "
                f"class is then predicted but not scored in fold {in_folds[0]})"
            )
        else:
            effect = f"only {len(in_folds)} of the {folds} folds test it"
        out.append(f"class {label} has {what}, fewer than the {folds} folds: {effect}")
    return out


def _shown_names(frame: pd.DataFrame, split_by: str) -> dict[str, str]:
    names = frame["log_name"] if split_by == RUN else frame["group"]
    return dict(zip(frame["group"].astype(str), names.astype(str), strict=True))


def _listed(names: list[str]) -> str:
    more = len(names) - NAMES_SHOWN
    return ", ".join(sorted(names)[:NAMES_SHOWN]) + (f" and {more} more" if more > 0 else "")


def rate_of_logs(frame: pd.DataFrame) -> tuple[float | None, str | None]:
    """The clock rate all the index's logs share, or None and a warning naming the rates."""
    logs = frame.drop_duplicates("log_id")
    by_rate: dict[float, list[str]] = {}
    for name, rate in zip(logs["log_name"], logs["log_rate_hz"], strict=True):
        by_rate.setdefault(_rounded(rate), []).append(str(name))
    if len(by_rate) == 1:
        return next(iter(by_rate)), None
    listed = "; ".join(
        f"{_hz(rate)} ({len(names)} log{'' if len(names) == 1 else 's'}: {_listed(names)})"
        for rate, names in sorted(by_rate.items())
    )
    return None, (
        f"the chosen logs run at {len(by_rate)} clock rates: {listed}; the version records "
        "no rate_hz, so pipelines that need one must be given it (choose logs of one rate "
        "with --filter 'rate == R')"
    )


def _rounded(rate: Any) -> float:
    return float(f"{float(rate):.{RATE_DIGITS}g}")


def _hz(rate: float) -> str:
    return f"{rate:g} Hz"
