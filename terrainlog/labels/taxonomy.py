"""The terrain taxonomy of a store: the terrain names labels may take, the class of each
terrain, and the numeric terrain attributes (with units and ranges) label events may carry.

It lives in `<store>/taxonomy.yaml`. A store without one uses the builtin default, which the
first label event writes there, so the store keeps the taxonomy its labels were checked with.
"""

from __future__ import annotations

import functools
import math
import os
import re
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from terrainlog.errors import TerrainlogError

if TYPE_CHECKING:
    from terrainlog.store import Store

__all__ = [
    "BUILTIN_TAXONOMY",
    "TAXONOMY_FILE",
    "Attribute",
    "Taxonomy",
    "TaxonomyError",
    "Terrain",
    "builtin_taxonomy",
    "ensure_taxonomy",
    "install_taxonomy",
    "load_taxonomy",
    "parse_taxonomy",
    "store_taxonomy",
    "taxonomy_path",
]

TAXONOMY_FILE = "taxonomy.yaml"
BUILTIN_TAXONOMY = Path(__file__).resolve().parent / "builtin_taxonomy.yaml"
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")


class TaxonomyError(TerrainlogError):
    """A taxonomy file is malformed: names the file, the field and what was expected."""

    def __init__(self, path: str | Path, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.path}: {field}: {problem}")


@dataclass(frozen=True)
class Terrain:
    name: str
    terrain_class: str
    description: str = ""


@dataclass(frozen=True)
class Attribute:
    """A numeric terrain attribute, such as softness, with its unit and allowed range."""

    name: str
    unit: str
    minimum: float
    maximum: float
    description: str = ""

    def check(self, value: float) -> str | None:
        """What is wrong with `value` for this attribute, or None."""
        if not math.isfinite(value):
            return f"attribute {self.name} {value!r} is not a finite number"
        if not self.minimum <= value <= self.maximum:
            return f"attribute {self.name} {value:g} outside {self.range_text()}"
        return None

    def range_text(self) -> str:
        return f"[{self.minimum:g}, {self.maximum:g}]"


@dataclass(frozen=True)
class Taxonomy:
    name: str
    classes: Mapping[str, str]  # class name -> description
    terrains: Mapping[str, Terrain]
    attributes: Mapping[str, Attribute]
    text: str
    path: str

    def class_of(self, label: str) -> str | None:
        terrain = self.terrains.get(label)
        return terrain.terrain_class if terrain else None

    def check_label(self, label: str) -> str | None:
        """What is wrong with `label` (a terrain name), or None."""
        if label in self.terrains:
            return None
        return (
            f"label {label!r} is not in the taxonomy; allowed: {', '.join(sorted(self.terrains))}"
        )

    def check_attributes(self, attributes: Mapping[str, float]) -> list[str]:
        problems = []
        for name, value in attributes.items():
            attribute = self.attributes.get(name)
            if attribute is None:
                problems.append(
                    f"attribute {name!r} is not in the taxonomy; known: {self.attributes_text()}"
                )
            elif (problem := attribute.check(value)) is not None:
                problems.append(problem)
        return problems

    def attributes_text(self) -> str:
        if not self.attributes:
            return "none"
        return ", ".join(
            f"{a.name} [{a.unit}] in {a.range_text()}" for a in self.attributes.values()
        )


def taxonomy_path(store: Store) -> Path:
    return Path(store.root) / TAXONOMY_FILE


def builtin_taxonomy() -> Taxonomy:
    return load_taxonomy(BUILTIN_TAXONOMY)


def load_taxonomy(path: str | Path) -> Taxonomy:
    path = Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise TaxonomyError(path, "(file)", "no such taxonomy file") from None
    return _load(path, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=16)
def _load(path: Path, _mtime_ns: int, _size: int) -> Taxonomy:
    """The taxonomy in `path`, parsed once per version of the file."""
    return parse_taxonomy(path.read_text(), path)


def store_taxonomy(store: Store) -> Taxonomy:
    """The store's taxonomy, or the builtin default where the store has none yet."""
    path = taxonomy_path(store)
    return load_taxonomy(path) if path.is_file() else builtin_taxonomy()


def ensure_taxonomy(store: Store) -> Taxonomy:
    """The store's taxonomy, writing the builtin default into the store where it has none."""
    path = taxonomy_path(store)
    if not path.is_file():
        _place(path, BUILTIN_TAXONOMY.read_text(), replace=False)
    return load_taxonomy(path)


def install_taxonomy(store: Store, source: str | Path) -> Taxonomy:
    """Validate `source` and make it the store's taxonomy."""
    taxonomy = load_taxonomy(source)
    _place(taxonomy_path(store), taxonomy.text, replace=True)
    return load_taxonomy(taxonomy_path(store))


def _place(path: Path, text: str, *, replace: bool) -> None:
    """Write `text` to `path` atomically; without `replace`, a file already there wins."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    with tmp.open("w") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    try:
        if replace:
            tmp.replace(path)
        else:
            os.link(tmp, path)
    except FileExistsError:
        pass
    finally:
        tmp.unlink(missing_ok=True)


def parse_taxonomy(text: str, path: str | Path) -> Taxonomy:
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TaxonomyError(path, "(yaml)", f"not valid YAML: {exc}") from exc
    return _Parser(path).taxonomy(raw, text)


class _Parser:
    def __init__(self, path: str | Path) -> None:
        self.path = path

    def fail(self, where: str, problem: str) -> TaxonomyError:
        return TaxonomyError(self.path, where, problem)

    def mapping(self, value: Any, where: str, allowed: set[str] | None = None) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a mapping, got {type(value).__name__}")
        for key in value:
            if not isinstance(key, str):
                raise self.fail(where, f"key {key!r} is not a string")
        if allowed is not None:
            unknown = sorted(set(value) - allowed)
            if unknown:
                raise self.fail(
                    f"{where}.{unknown[0]}" if where else unknown[0],
                    f"unknown key; expected one of: {', '.join(sorted(allowed))}",
                )
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, "expected a non-empty string")
        return value

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(where, "expected a finite number")
        return float(value)

    def unit(self, value: Any, where: str) -> str:
        """A unit name; a bare YAML number such as `unit: 1` (dimensionless) is taken as text."""
        is_number = isinstance(value, int) and not isinstance(value, bool)
        return self.text(str(value) if is_number else value, where)

    def optional_text(self, fields: Mapping[str, Any], key: str, where: str) -> str:
        value = fields.get(key)
        return "" if value is None else self.text(value, f"{where}.{key}")

    def names(self, value: Any, where: str, *, empty: bool = False) -> dict[str, Any]:
        entries = self.mapping(value, where)
        if not entries and not empty:
            raise self.fail(where, "expected at least one entry")
        for name in entries:
            if not _NAME.match(name):
                raise self.fail(
                    f"{where}.{name}",
                    "names are lowercase letters, digits and '_', e.g. sandy_loam",
                )
        return entries

    def taxonomy(self, raw: Any, text: str) -> Taxonomy:
        top = self.mapping(raw, "", {"name", "classes", "terrains", "attributes"})
        for key in ("name", "classes", "terrains"):
            if key not in top:
                raise self.fail(key, "missing")
        classes = {
            name: self.class_description(name, entry)
            for name, entry in self.names(top["classes"], "classes").items()
        }
        terrains = {
            name: self.terrain(name, entry, classes)
            for name, entry in self.names(top["terrains"], "terrains").items()
        }
        attributes = {
            name: self.attribute(name, entry)
            for name, entry in self.names(
                top.get("attributes") or {}, "attributes", empty=True
            ).items()
        }
        return Taxonomy(
            name=self.text(top["name"], "name"),
            classes=classes,
            terrains=terrains,
            attributes=attributes,
            text=text,
            path=str(self.path),
        )

    def class_description(self, name: str, entry: Any) -> str:
        where = f"classes.{name}"
        return self.optional_text(
            self.mapping(entry or {}, where, {"description"}), "description", where
        )

    def terrain(self, name: str, entry: Any, classes: Mapping[str, str]) -> Terrain:
        where = f"terrains.{name}"
        fields = self.mapping(entry, where, {"class", "description"})
        if "class" not in fields:
            raise self.fail(f"{where}.class", "missing")
        terrain_class = fields["class"]
        if terrain_class not in classes:
            raise self.fail(
                f"{where}.class",
                f"unknown class {terrain_class!r}; classes: {', '.join(classes)}",
            )
        return Terrain(name, terrain_class, self.optional_text(fields, "description", where))

    def attribute(self, name: str, entry: Any) -> Attribute:
        where = f"attributes.{name}"
        fields = self.mapping(entry, where, {"unit", "min", "max", "description"})
        for key in ("unit", "min", "max"):
            if key not in fields:
                raise self.fail(f"{where}.{key}", "missing")
        minimum = self.number(fields["min"], f"{where}.min")
        maximum = self.number(fields["max"], f"{where}.max")
        if minimum >= maximum:
            raise self.fail(where, f"min {minimum:g} is not below max {maximum:g}")
        return Attribute(
            name,
            self.unit(fields["unit"], f"{where}.unit"),
            minimum,
            maximum,
            self.optional_text(fields, "description", where),
        )
