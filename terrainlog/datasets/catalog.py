"""The datasets table and the tags table: recording versions, tags, and resolving references."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

from terrainlog.datasets.model import (
    DATASETS_SCHEMA,
    TAGS_SCHEMA,
    DatasetError,
    DatasetRef,
    DatasetVersion,
    check_tag,
    parse_ref,
)
from terrainlog.store import Store, Table

__all__ = ["Catalog", "TagMove"]


@dataclass(frozen=True)
class TagMove:
    name: str
    tag: str
    version: int
    previous: int | None  # the version the tag named before, if any


class Catalog:
    """The dataset versions and tags of one store (`tables/datasets`, `tables/dataset_tags`)."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self.versions = Table(store.root / "tables" / "datasets", DATASETS_SCHEMA)
        self.tag_table = Table(store.root / "tables" / "dataset_tags", TAGS_SCHEMA)

    def all_versions(self) -> list[DatasetVersion]:
        rows = self.versions.read().sort_by([("name", "ascending"), ("version", "ascending")])
        return [DatasetVersion.from_row(row) for row in rows.to_pylist()]

    def versions_of(self, name: str) -> list[DatasetVersion]:
        return [v for v in self.all_versions() if v.name == name]

    def tags(self) -> dict[str, dict[str, int]]:
        """{dataset name: {tag: version}}: the latest row of every (name, tag) decides."""
        out: dict[str, dict[str, int]] = {}
        for row in self.tag_table.read().sort_by("seq").to_pylist():
            out.setdefault(row["name"], {})[row["tag"]] = int(row["version"])
        return out

    def resolve(self, ref: str | DatasetRef) -> DatasetVersion:
        """The version `ref` names (NAME@N, NAME@TAG, NAME): an error lists what exists."""
        parsed = parse_ref(ref) if isinstance(ref, str) else ref
        versions = self.versions_of(parsed.name)
        if not versions:
            names = sorted({v.name for v in self.all_versions()})
            known = ", ".join(names) if names else "none yet (create one with dataset create)"
            raise DatasetError(f"no dataset named {parsed.name!r}; datasets: {known}")
        tags = self.tags().get(parsed.name, {})
        wanted = versions[-1].version if parsed.version is None else parsed.version
        if parsed.tag is not None:
            if parsed.tag not in tags:
                raise DatasetError(
                    f"{parsed}: dataset {parsed.name} has no tag {parsed.tag!r}; "
                    f"{_describe(versions, tags)}"
                )
            wanted = tags[parsed.tag]
        for version in versions:
            if version.version == wanted:
                return version
        raise DatasetError(
            f"{parsed}: dataset {parsed.name} has no version {wanted}; {_describe(versions, tags)}"
        )

    def add(self, name: str, make: Callable[[int], DatasetVersion]) -> DatasetVersion:
        """Append the version `make(number)` builds, numbered next for `name`, atomically."""
        with self.store.lock():
            numbers = [v.version for v in self.versions_of(name)]
            version = make(max(numbers, default=0) + 1)
            self.versions.append([version.as_row()], f"dataset create {version.ref}")
        return version

    def tag(self, ref: str, tag: str) -> TagMove:
        """Point `tag` of the dataset at the version `ref` names (moving it if it exists)."""
        check_tag(tag)
        with self.store.lock():
            version = self.resolve(ref)
            previous = self.tags().get(version.name, {}).get(tag)
            if previous != version.version:
                seq = self.tag_table.read().num_rows + 1
                row = {
                    "name": version.name,
                    "tag": tag,
                    "version": version.version,
                    "tagged_at": datetime.now(UTC),
                    "seq": seq,
                }
                self.tag_table.append([row], f"dataset tag {version.ref} {tag}")
        return TagMove(version.name, tag, version.version, previous)


def _describe(versions: list[DatasetVersion], tags: dict[str, int]) -> str:
    numbers = ", ".join(str(v.version) for v in versions)
    named = ", ".join(f"{t} -> {n}" for t, n in sorted(tags.items()))
    return f"versions: {numbers}" + (f"; tags: {named}" if named else "")
