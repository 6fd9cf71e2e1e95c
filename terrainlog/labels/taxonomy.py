"""The terrain taxonomy of a store: the terrain names labels may take, the class of each
terrain, and the numeric terrain attributes (with units and ranges) label events may carry.

It lives in `<store>/taxonomy.yaml`. A store without one uses the builtin default, which the
first label event writes there, so the store keeps the taxonomy its labels were checked with.
`add_terrains` (`terrainlog labels taxonomy add`) and `admit_labels` (source labels met at
ingest) extend it: the file is rewritten atomically under the store's lock, and a terrain the
builtin knows takes the builtin's class; others go to the class `unclassified` until
`add NAME --class C` moves them.
"""

from __future__ import annotations

import functools
import math
import os
import re
import shlex
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from terrainlog.errors import TerrainlogError
from terrainlog.store.files import BucketPath, ObjectStat, StorePath, read_small, store_location

if TYPE_CHECKING:
    from terrainlog.store import Store

__all__ = [
    "BUILTIN_NAME",
    "BUILTIN_TAXONOMY",
    "TAXONOMY_FILE",
    "UNCLASSIFIED",
    "Attribute",
    "Taxonomy",
    "TaxonomyEdit",
    "TaxonomyError",
    "Terrain",
    "add_terrains",
    "admit_labels",
    "builtin_taxonomy",
    "ensure_taxonomy",
    "install_taxonomy",
    "is_terrain_name",
    "load_taxonomy",
    "parse_taxonomy",
    "store_taxonomy",
    "suggest_terrain_name",
    "taxonomy_json",
    "taxonomy_lines",
    "taxonomy_path",
]

TAXONOMY_FILE = "taxonomy.yaml"
TAXONOMY_LIMIT = 4 << 20  # bytes: a taxonomy is a page of YAML
BUILTIN_TAXONOMY = Path(__file__).resolve().parent / "builtin_taxonomy.yaml"
BUILTIN_NAME = "the builtin taxonomy"
UNCLASSIFIED = "unclassified"
UNCLASSIFIED_DESCRIPTION = (
    "terrains added without a class (from source labels at ingest); "
    "`terrainlog labels taxonomy add NAME --class C` gives them one"
)
_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_NAME_RULE = "lowercase letters, digits and '_', starting with a letter"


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

    @property
    def is_builtin(self) -> bool:
        return Path(self.path) == BUILTIN_TAXONOMY

    @property
    def where(self) -> str:
        """The file this taxonomy came from, as messages name it."""
        return BUILTIN_NAME if self.is_builtin else self.path

    def check_label(self, label: str) -> str | None:
        """What is wrong with `label` (a terrain name), or None."""
        if label in self.terrains:
            return None
        allowed = ", ".join(sorted(self.terrains))
        problem = f"label {label!r} is not in {self._the()}; allowed: {allowed}"
        if not is_terrain_name(label):
            return f"{problem}; {_name_problem([label])}"
        return f"{problem}; add it with: {self.add_command([label])}"

    def add_command(self, names: Iterable[str], store_root: StorePath | None = None) -> str:
        """The command that adds terrains `names` to the store this taxonomy belongs to."""
        root = store_root or self.store_root()
        store = "STORE" if root is None else shlex.quote(str(root))
        classes = ", ".join(c for c in self.classes if c != UNCLASSIFIED)
        return (
            f"terrainlog labels taxonomy add {' '.join(names)} --class CLASS --store {store} "
            f"(classes: {classes})"
        )

    def store_root(self) -> StorePath | None:
        """The store whose `taxonomy.yaml` this is, or None (the builtin, another file)."""
        path = store_location(self.path)
        if self.is_builtin or path.name != TAXONOMY_FILE:
            return None
        return path.parent

    def check_attributes(self, attributes: Mapping[str, float]) -> list[str]:
        problems = []
        for name, value in attributes.items():
            attribute = self.attributes.get(name)
            if attribute is None:
                problems.append(
                    f"attribute {name!r} is not in {self._the()}; known: {self.attributes_text()}"
                )
            elif (problem := attribute.check(value)) is not None:
                problems.append(problem)
        return problems

    def _the(self) -> str:
        return BUILTIN_NAME if self.is_builtin else f"the taxonomy {self.path}"

    def attributes_text(self) -> str:
        if not self.attributes:
            return "none"
        return ", ".join(
            f"{a.name} [{a.unit}] in {a.range_text()}" for a in self.attributes.values()
        )


def taxonomy_path(store: Store) -> StorePath:
    return store.root / TAXONOMY_FILE


def builtin_taxonomy() -> Taxonomy:
    return load_taxonomy(BUILTIN_TAXONOMY)


def load_taxonomy(path: str | StorePath) -> Taxonomy:
    path = store_location(path) if isinstance(path, str) and path.startswith("s3://") else path
    path = path if isinstance(path, BucketPath) else Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise TaxonomyError(str(path), "(file)", "no such taxonomy file") from None
    version = stat.etag if isinstance(stat, ObjectStat) else stat.st_ino
    return _load(path, version, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=16)
def _load(path: StorePath, _inode: int | str, _mtime_ns: int, _size: int) -> Taxonomy:
    """The taxonomy in `path`, parsed once per version of the file (on S3: per ETag). Only a
    regular file is read (a link is followed to one; a FIFO, a device or /proc is refused,
    never waited on), and only UTF-8 text."""
    local = path.resolve() if isinstance(path, Path) else path
    if isinstance(local, Path) and local.parts[1:2] in (("proc",), ("sys",), ("dev",)):
        raise TaxonomyError(str(path), "(file)", f"leads to {local}, not a taxonomy file")
    try:
        data = read_small(local, TAXONOMY_LIMIT)
    except FileNotFoundError:
        raise TaxonomyError(str(path), "(file)", "no such taxonomy file") from None
    except (OSError, ValueError) as exc:
        raise TaxonomyError(str(path), "(file)", f"cannot read it: {exc}") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TaxonomyError(
            str(path),
            "(file)",
            f"not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})",
        ) from exc
    return parse_taxonomy(text, str(path))


def store_taxonomy(store: Store) -> Taxonomy:
    """The store's taxonomy, or the builtin default where the store has none yet."""
    path = taxonomy_path(store)
    return load_taxonomy(path) if _present(path) else builtin_taxonomy()


def ensure_taxonomy(store: Store) -> Taxonomy:
    """The store's taxonomy, writing the builtin default into the store where it has none."""
    path = taxonomy_path(store)
    if not _present(path):
        _place(path, BUILTIN_TAXONOMY.read_text(), replace=False)
    return load_taxonomy(path)


def _present(path: StorePath) -> bool:
    """Whether the store has a taxonomy file: something there that is not one (a FIFO, a
    link) is not taken for none, it is read and refused."""
    if isinstance(path, Path):
        return path.is_symlink() or path.exists()
    return path.is_file()


def install_taxonomy(store: Store, source: str | Path) -> Taxonomy:
    """Validate `source` and make it the store's taxonomy."""
    taxonomy = load_taxonomy(source)
    with store.lock():
        _place(taxonomy_path(store), taxonomy.text, replace=True)
    return load_taxonomy(taxonomy_path(store))


def _place(path: StorePath, text: str, *, replace: bool) -> None:
    """Write `text` to `path` atomically; without `replace`, a file already there wins (on
    S3 one PUT, conditional on no object being there without `replace`)."""
    if isinstance(path, BucketPath):
        path.put(text.encode(), if_absent=not replace)
        return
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
        _sync_folder(path.parent)
    except FileExistsError:
        pass
    finally:
        tmp.unlink(missing_ok=True)


def _sync_folder(folder: Path) -> None:
    """Make a rename or link in `folder` durable."""
    handle = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def is_terrain_name(name: str) -> bool:
    """Whether `name` can be a terrain (or class, attribute) name of a taxonomy."""
    return bool(_NAME.match(name))


def suggest_terrain_name(label: str) -> str | None:
    """A terrain name close to `label` ('Dirt Road' -> 'dirt_road'), or None."""
    name = re.sub(r"[^a-z0-9]+", "_", label.strip().lower()).strip("_")
    return name if is_terrain_name(name) else None


def _name_problem(labels: Iterable[str]) -> str:
    """Why `labels` cannot be terrain names, with the name each could be instead."""
    labels = list(labels)
    quoted = ", ".join(map(repr, labels))
    verb = "cannot be a terrain name" if len(labels) == 1 else "cannot be terrain names"
    hints = [
        f"{label!r} -> {suggestion}"
        for label in labels
        if (suggestion := suggest_terrain_name(label)) and suggestion != label
    ]
    advice = f"; e.g. {', '.join(hints)}" if hints else ""
    return f"{quoted} {verb} ({_NAME_RULE}){advice}"


@dataclass(frozen=True)
class TaxonomyEdit:
    """What `add_terrains` did to a store's taxonomy file."""

    path: StorePath
    added: Mapping[str, str] = field(default_factory=dict)  # new terrain -> its class
    moved: Mapping[str, str] = field(default_factory=dict)  # left `unclassified` -> class
    present: tuple[str, ...] = ()  # already there, in the class asked for

    @property
    def changed(self) -> bool:
        return bool(self.added or self.moved)


def add_terrains(
    store: Store,
    names: Iterable[str],
    *,
    terrain_class: str | None = None,
    description: str = "",
) -> TaxonomyEdit:
    """Add terrains `names` to the store's taxonomy (`terrainlog labels taxonomy add`).

    A new terrain takes `terrain_class`; without one, the builtin's class (and description)
    where the builtin knows the name and the store's taxonomy has that class, else
    `unclassified`. `description` goes with new
    terrains the builtin does not describe. A terrain already in `unclassified` moves to
    `terrain_class`; one in another class is an error. A store without a taxonomy file gets
    the builtin one extended. The file is rewritten atomically under the store's lock (which
    is re-entrant on one Store object, so a caller may hold it already), and only when
    something changes.
    """
    wanted = list(dict.fromkeys(names))
    if not wanted:
        raise TaxonomyError(str(taxonomy_path(store)), "terrains", "no terrain names to add")
    with store.lock():
        current = store_taxonomy(store)
        _check_new_names(current, wanted, terrain_class)
        edit = _plan(current, taxonomy_path(store), wanted, terrain_class, description)
        if edit.changed:
            _place(edit.path, _edited_text(current, edit, description), replace=True)
    return edit


def _check_new_names(current: Taxonomy, names: list[str], terrain_class: str | None) -> None:
    bad = [name for name in names if not is_terrain_name(name)]
    if bad:
        raise TaxonomyError(current.where, "terrains", _name_problem(bad))
    if terrain_class is not None and terrain_class not in {*current.classes, UNCLASSIFIED}:
        classes = ", ".join(c for c in current.classes if c != UNCLASSIFIED)
        raise TaxonomyError(
            current.where, "classes", f"no class {terrain_class!r}; classes: {classes}"
        )


def _plan(
    current: Taxonomy,
    path: StorePath,
    names: list[str],
    terrain_class: str | None,
    description: str,
) -> TaxonomyEdit:
    builtin = builtin_taxonomy()
    added: dict[str, str] = {}
    moved: dict[str, str] = {}
    present: list[str] = []
    conflicts: list[str] = []
    for name in names:
        old = current.class_of(name)
        if old is None:
            added[name] = terrain_class or _builtin_class(builtin, current, name)
        elif terrain_class in (None, old):
            present.append(name)
        elif old == UNCLASSIFIED:
            moved[name] = str(terrain_class)
        else:
            conflicts.append(f"{name} is in class {old}")
    if conflicts:
        raise TaxonomyError(
            current.where,
            "terrains",
            f"{'; '.join(conflicts)}, not {terrain_class}; edit the file to move a "
            "classified terrain",
        )
    return TaxonomyEdit(path, added, moved, tuple(present))


def _builtin_class(builtin: Taxonomy, current: Taxonomy, name: str) -> str:
    """The builtin's class of terrain `name` where `current` has that class, else unclassified."""
    terrain_class = builtin.class_of(name)
    return terrain_class if terrain_class and terrain_class in current.classes else UNCLASSIFIED


def _edited_text(current: Taxonomy, edit: TaxonomyEdit, description: str) -> str:
    """The text of `current` with `edit` applied, checked by parsing it back."""
    raw = yaml.safe_load(current.text)
    builtin = builtin_taxonomy()
    for name, terrain_class in edit.added.items():
        known = builtin.terrains.get(name)
        text = known.description if known else description
        raw["terrains"][name] = {"class": terrain_class, **({"description": text} if text else {})}
    for name, terrain_class in edit.moved.items():
        raw["terrains"][name]["class"] = terrain_class
    _tidy_unclassified(raw)
    text = _header(current.text) + yaml.safe_dump(
        raw, sort_keys=False, allow_unicode=True, width=96
    )
    parse_taxonomy(text, str(edit.path))
    return text


def _tidy_unclassified(raw: dict[str, Any]) -> None:
    """Add the `unclassified` class where a terrain needs it; drop it where none does."""
    used = any(entry["class"] == UNCLASSIFIED for entry in raw["terrains"].values())
    classes = raw["classes"]
    if used and UNCLASSIFIED not in classes:
        classes[UNCLASSIFIED] = {"description": UNCLASSIFIED_DESCRIPTION}
    elif not used and (classes.get(UNCLASSIFIED) or {}).get("description") == (
        UNCLASSIFIED_DESCRIPTION
    ):
        del classes[UNCLASSIFIED]


def _header(text: str) -> str:
    """The comment lines a taxonomy file starts with (kept when the file is rewritten)."""
    lines = []
    for line in text.splitlines(keepends=True):
        if not line.startswith("#"):
            break
        lines.append(line)
    return "".join(lines)


def admit_labels(
    store: Store, labels: Iterable[str | None], *, strict: bool, source: str
) -> list[str]:
    """Meet the labels a source log carries (`source` names it) with the store's taxonomy.

    Labels the taxonomy lacks are added as terrains (see `add_terrains`) and returned, sorted;
    with `strict`, nothing is added and TaxonomyError names the taxonomy file, the labels,
    `source` and the command that adds them. Labels are taken as they are (None and "" mean
    no label); one that cannot be a terrain name is an error naming it. Takes the store's
    lock to write (re-entrant on one Store object).
    """
    wanted = sorted({label for label in labels if label})
    bad = [label for label in wanted if not is_terrain_name(label)]
    if bad:
        raise TaxonomyError(source, "terrain labels", _name_problem(bad))
    taxonomy = store_taxonomy(store)
    unknown = [label for label in wanted if label not in taxonomy.terrains]
    if not unknown:
        return []
    if strict:
        raise TaxonomyError(
            taxonomy.where,
            "terrains",
            f"lacks the labels of {source}: {', '.join(unknown)}; add them with: "
            f"{taxonomy.add_command(unknown, store.root)}",
        )
    edit = add_terrains(store, unknown, description=f"added at ingest from {source}")
    return sorted(edit.added)


def taxonomy_lines(store: Store) -> list[str]:
    """The store's taxonomy as `terrainlog labels taxonomy list` prints it."""
    taxonomy = store_taxonomy(store)
    where = taxonomy_path(store)
    origin = (
        str(where)
        if where.is_file()
        else f"builtin default; the first label event writes it to {where}"
    )
    lines = [f"taxonomy {taxonomy.name} ({origin})", "classes and terrains:"]
    for name, description in taxonomy.classes.items():
        terrains = [t.name for t in taxonomy.terrains.values() if t.terrain_class == name]
        about = f"  ({description})" if description else ""
        lines.append(f"  {name}: {', '.join(terrains) or '-'}{about}")
    lines.append("attributes:")
    for a in taxonomy.attributes.values():
        about = f": {a.description}" if a.description else ""
        lines.append(f"  {a.name} [{a.unit}] in {a.range_text()}{about}")
    return lines


def taxonomy_json(store: Store) -> dict[str, Any]:
    """The store's taxonomy as `terrainlog labels taxonomy list --json` prints it."""
    taxonomy = store_taxonomy(store)
    terrains = list(taxonomy.terrains.values())
    return {
        "name": taxonomy.name,
        "path": str(taxonomy_path(store)),
        "builtin": taxonomy.is_builtin,
        "classes": [
            {
                "name": name,
                "description": description,
                "terrains": [t.name for t in terrains if t.terrain_class == name],
            }
            for name, description in taxonomy.classes.items()
        ],
        "terrains": [
            {"name": t.name, "class": t.terrain_class, "description": t.description}
            for t in terrains
        ],
        "attributes": [
            {
                "name": a.name,
                "unit": a.unit,
                "min": a.minimum,
                "max": a.maximum,
                "description": a.description,
            }
            for a in taxonomy.attributes.values()
        ],
    }


def parse_taxonomy(text: str, path: str | Path) -> Taxonomy:
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TaxonomyError(path, "(yaml)", f"not valid YAML: {_yaml_problem(exc)}") from exc
    except RecursionError as exc:
        raise TaxonomyError(path, "(yaml)", "not valid YAML: nested too deep") from exc
    return _Parser(path).taxonomy(raw, text)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """PyYAML's error on one line: what is wrong and where (a `!!python/...` tag, which the
    safe loader never constructs, says so)."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}: " if mark is not None else ""
    return where + " ".join(str(problem).split())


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
