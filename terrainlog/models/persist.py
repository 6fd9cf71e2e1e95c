"""Saving and loading fitted pipelines with skops, never with pickle.

`save_model(estimator, path)` writes a skops file atomically and returns its sha256;
`load_model(path, expected_sha256)` checks the file's sha256 first (a mismatch raises
`ModelIntegrityError` and nothing is read), then loads it with skops trusting exactly the
types in `TRUSTED_TYPES` (`trusted_types()`): the classes of the registered pipelines and
the parts their registrations name (`terrainlog.models.registry`), and the scikit-learn, aeon
and numpy types they are made of (`LIBRARY_TYPES`). A file holding any other type is
refused (`UntrustedModelError`, naming the types), so a model file cannot make the loader
build arbitrary objects. A file that is missing, unreadable, or not a whole skops file
(truncated, planted junk, a zip without the skops schema) raises `ModelFileError` naming
the file and the problem.

aeon's QUANT and Hydra hold torch tensors, which skops cannot write; their pipelines persist
them as numpy arrays (`terrainlog.models.torchfree`).

Networks (the learned pipelines of `terrainlog.models.learned`) are saved as one safetensors
file instead: the weights and statistics as tensors, and a JSON description in the header's
metadata (key `terrainlog`: format, version, the estimator's registered name, its
parameters, fitted attributes and network configuration). Loading checks the sha256 first,
as for skops files, then reads the header as data: only registered pipelines whose
estimator is tagged `learned` are built (`registry.network_estimator`; any other name is an
`UntrustedModelError`), tensors are read by safetensors (no code runs), and a file whose
header, tensors or description do not fit is a `ModelFileError`. `load_model` tells the two
formats apart by their first bytes (a zip for skops).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
import struct
import tempfile
from pathlib import Path
from typing import Any

from terrainlog.errors import TerrainlogError

__all__ = [
    "LIBRARY_TYPES",
    "NETWORK_FORMAT",
    "TRUSTED_TYPES",  # noqa: F822 (module __getattr__)
    "ModelFileError",
    "ModelIntegrityError",
    "UntrustedModelError",
    "file_sha256",
    "load_model",
    "load_run_model",
    "save_model",
]

LIBRARY_TYPES: tuple[str, ...] = (
    # scikit-learn (skops trusts its estimators already; listed to say what the files hold)
    "sklearn.ensemble._forest.ExtraTreesClassifier",
    "sklearn.ensemble._weight_boosting.AdaBoostClassifier",
    "sklearn.impute._base.SimpleImputer",
    "sklearn.linear_model._ridge.RidgeClassifier",
    "sklearn.linear_model._ridge.RidgeClassifierCV",
    "sklearn.multiclass.OneVsRestClassifier",
    "sklearn.multiclass._ConstantPredictor",
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.MinMaxScaler",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.preprocessing._label.LabelBinarizer",
    "sklearn.svm._classes.LinearSVC",
    "sklearn.svm._classes.SVC",
    "sklearn.tree._classes.DecisionTreeClassifier",
    "sklearn.tree._classes.ExtraTreeClassifier",
    "sklearn.tree._tree.Tree",
    # aeon
    "aeon.classification.convolution_based._hydra._SparseScaler",
    "aeon.classification.convolution_based._mr_hydra.MultiRocketHydraClassifier",
    "aeon.classification.interval_based._quant.QUANTClassifier",
    "aeon.transformations.collection.convolution_based._hydra.HydraTransformer",
    "aeon.transformations.collection.convolution_based._minirocket.MiniRocket",
    "aeon.transformations.collection.convolution_based._multirocket.MultiRocket",
    "aeon.transformations.collection.interval_based._quant.QUANTTransformer",
    # numpy
    "numpy.dtype",
)
"""The scikit-learn, aeon and numpy types terrainlog's saved pipelines are made of."""


def trusted_types() -> tuple[str, ...]:
    """Every type a skops model file may hold: the registered pipelines' classes and the
    parts their registrations name (`registry.trusted_types`), then `LIBRARY_TYPES`."""
    from terrainlog.models.registry import trusted_types as registered

    return (*registered(), *LIBRARY_TYPES)


def __getattr__(name: str) -> Any:
    if name == "TRUSTED_TYPES":  # computed from the registry on each read
        return trusted_types()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class ModelIntegrityError(TerrainlogError):
    """A model file's sha256 is not the one expected: it was changed or is another file."""


class ModelFileError(TerrainlogError):
    """A model file is missing, unreadable, or not a whole skops file."""


def _problem(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class UntrustedModelError(TerrainlogError):
    """A model file holds types terrainlog does not trust to load."""


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file, hex."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


NETWORK_FORMAT = "terrainlog-network"
_NETWORK_VERSION = 1
_MAX_HEADER = 64 << 20
MAX_MODEL_BYTES = 4 << 30  # a model file larger than this is refused before it is read
_MAX_JSON_DEPTH = 64  # nesting of a network file's JSON header and description
_SPECIAL_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')


def _json_depth(text: bytes) -> int:
    """How deeply a JSON text nests arrays and objects (brackets inside strings not counted),
    measured without parsing it, so that a header of 100,000 `[` is refused, not recursed."""
    import numpy as np

    bare = np.frombuffer(_JSON_STRING.sub(b'""', text), dtype=np.uint8)
    if bare.size == 0:
        return 0
    step = np.isin(bare, (ord("["), ord("{"))).astype(np.int64)
    step -= np.isin(bare, (ord("]"), ord("}")))
    return int(np.cumsum(step).max())


def _json(source: Path, text: bytes | str, what: str) -> Any:
    if not isinstance(text, str | bytes):
        raise TypeError(f"the {what} is a {type(text).__name__}, not text")
    raw = text.encode() if isinstance(text, str) else text
    depth = _json_depth(raw)
    if depth > _MAX_JSON_DEPTH:
        raise _not_a_network(source, f"its {what} nests {depth} levels (at most {_MAX_JSON_DEPTH})")
    return json.loads(raw)


def save_model(estimator: Any, path: str | Path) -> str:
    """Write `estimator` to `path` (skops format, or safetensors + JSON for a network;
    atomically); returns the file's sha256."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if hasattr(estimator, "network_payload"):
        data = _network_bytes(estimator, target)
    else:
        data = _skops_bytes(estimator, target)
    _write_atomic(target, data)
    return hashlib.sha256(data).hexdigest()


def _skops_bytes(estimator: Any, target: Path) -> bytes:
    import skops.io as sio  # type: ignore[import-untyped,unused-ignore]

    data: bytes = sio.dumps(estimator)
    untrusted = sorted(set(sio.get_untrusted_types(data=data)) - set(trusted_types()))
    if untrusted:
        raise UntrustedModelError(
            f"{target}: cannot save a model holding types the loader would refuse: "
            f"{', '.join(untrusted)}"
        )
    return data


def _network_bytes(estimator: Any, target: Path) -> bytes:
    from safetensors.numpy import save

    from terrainlog.models.registry import network_estimator

    meta, arrays = estimator.network_payload()
    given = getattr(estimator, "input_channel_names_", None)  # channel selection's rows
    if given is not None:
        meta = {**meta, "input_channel_names": [str(n) for n in given]}
    if network_estimator(str(meta.get("estimator"))) is None:
        raise UntrustedModelError(
            f"{target}: cannot save network estimator {meta.get('estimator')!r}: "
            "the loader would refuse it"
        )
    description = {"format": NETWORK_FORMAT, "version": _NETWORK_VERSION, **meta}
    text = json.dumps(description, sort_keys=True, allow_nan=False)
    data: bytes = save(arrays, metadata={"terrainlog": text})
    return data


def _write_atomic(target: Path, data: bytes) -> None:
    handle, staging = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        Path(staging).replace(target)
    except BaseException:
        Path(staging).unlink(missing_ok=True)
        raise


def load_model(path: str | Path, expected_sha256: str) -> Any:
    """The estimator saved at `path`, after checking that the file's sha256 is the one
    expected; refuses files holding types outside `TRUSTED_TYPES` and files that are not
    whole skops files (`ModelFileError`)."""
    import skops.io as sio

    source = Path(path)
    data = _read(source)
    actual = hashlib.sha256(data).hexdigest()
    if actual != expected_sha256.strip().lower():
        raise ModelIntegrityError(
            f"{source}: sha256 is {actual}, expected {expected_sha256}; refusing to load it"
        )
    if not data:
        raise ModelFileError(f"{source}: not a whole skops model file: it is empty")
    if _looks_like_safetensors(data):
        return _load_network(source, data)
    # The file is input from outside: skops meets a broken one with whatever its parsers
    # raise (BadZipFile, KeyError, JSONDecodeError, TypeError, ...), so every one of them
    # becomes the one error that names the file.
    trusted = trusted_types()
    try:
        untrusted = sorted(set(sio.get_untrusted_types(data=data)) - set(trusted))
    except Exception as exc:
        raise _not_a_model(source, exc) from exc
    if untrusted:
        raise UntrustedModelError(
            f"{source}: holds types terrainlog does not trust: {', '.join(untrusted)}"
        )
    try:
        return sio.loads(data, trusted=list(trusted))
    except Exception as exc:
        raise _not_a_model(source, exc) from exc


def _read(source: Path) -> bytes:
    """The file's bytes, after checking that it is a regular file (not a FIFO, a device or a
    link into /proc, /sys or /dev, which could block or never end) of at most MAX_MODEL_BYTES."""
    try:
        try:
            real = source.resolve()
        except RuntimeError:  # a loop of links (Python 3.11; later ones raise OSError)
            raise ModelFileError(f"{source}: a loop of links, not a model file") from None
        if any(real == root or root in real.parents for root in _SPECIAL_ROOTS):
            raise ModelFileError(f"{source}: resolves to {real}, not a model file")
        st = source.stat()
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):  # a folder: open says
            raise ModelFileError(f"{source}: not a regular file (a FIFO or a device?)")
        if st.st_size > MAX_MODEL_BYTES:
            raise ModelFileError(
                f"{source}: {st.st_size} bytes, more than a model file's "
                f"{MAX_MODEL_BYTES >> 20} MiB"
            )
        with source.open("rb") as handle:
            data = handle.read(MAX_MODEL_BYTES + 1)
        if len(data) > MAX_MODEL_BYTES:
            raise ModelFileError(f"{source}: grew past {MAX_MODEL_BYTES >> 20} MiB while read")
        return data
    except FileNotFoundError:
        raise ModelFileError(
            f"{source}: the model file is missing; run `terrainlog store verify`"
        ) from None
    except OSError as exc:
        raise ModelFileError(f"{source}: cannot read the model file: {_problem(exc)}") from exc


def _not_a_model(source: Path, exc: BaseException) -> ModelFileError:
    return ModelFileError(
        f"{source}: not a whole skops model file (truncated, damaged or not a model): "
        f"{_problem(exc)}"
    )


def _looks_like_safetensors(data: bytes) -> bool:
    """A safetensors file: an 8-byte little-endian header length, then a JSON object."""
    return not data.startswith(b"PK") and len(data) > 8 and data[8:9] == b"{"


def _not_a_network(source: Path, problem: str) -> ModelFileError:
    return ModelFileError(
        f"{source}: not a whole terrainlog network file (truncated, damaged or not a model): "
        f"{problem}"
    )


def _network_description(source: Path, data: bytes) -> dict[str, Any]:
    (size,) = struct.unpack("<Q", data[:8])
    if size > min(len(data) - 8, _MAX_HEADER):
        raise _not_a_network(source, f"header of {size} bytes in a file of {len(data)}")
    try:
        header = _json(source, data[8 : 8 + size], "JSON header")
        text = header["__metadata__"]["terrainlog"]
        description = _json(source, text, "description")
    except (ValueError, KeyError, TypeError) as exc:
        raise _not_a_network(source, f"no terrainlog description ({_problem(exc)})") from exc
    if not isinstance(description, dict) or description.get("format") != NETWORK_FORMAT:
        raise _not_a_network(source, "its description is not a terrainlog network's")
    if description.get("version") != _NETWORK_VERSION:
        raise _not_a_network(source, f"format version {description.get('version')!r}")
    return description


def _load_network(source: Path, data: bytes) -> Any:
    from safetensors.numpy import load

    from terrainlog.models.learned import learned_class
    from terrainlog.models.registry import PIPELINES, network_estimator

    description = _network_description(source, data)
    name = description.get("estimator")
    if not isinstance(name, str) or network_estimator(name) is None:
        known = [n for n in PIPELINES if network_estimator(n) is not None]
        raise UntrustedModelError(
            f"{source}: names network estimator {name!r}, which terrainlog does not trust; "
            f"known: {', '.join(known)}"
        )
    try:
        arrays = load(data)
        model = learned_class(name).from_network_payload(description, arrays)
        given = description.get("input_channel_names")
        if given is not None:  # fitted on some of X's rows (channel_select.restrict)
            model.input_channel_names_ = tuple(str(n) for n in given)
        return model
    except Exception as exc:
        raise _not_a_network(source, _problem(exc)) from exc


def load_run_model(store: Any, run: dict[str, Any]) -> Any:
    """The fitted pipeline of a runs-table row, read the way `predict` reads it: the object
    its `model_sha256` names, checked to be in the store (size, then sha256), of trusted
    types and kind, and a fitted terrainlog pipeline whose class codes are the run's. Every
    failure is one error naming the file (`models promote` calls it before a run becomes
    current, so a forged run row never does)."""
    from terrainlog.models.base import SegmentClassifier

    sha = str(run.get("model_sha256") or "")
    path = store.object_path(sha, f"the model of run {run['run_id']}")
    model = load_model(path, sha)
    codes = getattr(model, "classes_", None)
    if not isinstance(model, SegmentClassifier) or codes is None:
        raise ModelFileError(
            f"{path}: holds a {type(model).__name__}, not a fitted terrainlog pipeline "
            f"(run {run['run_id']})"
        )
    classes = list(run.get("classes") or [])
    if not all(0 <= int(c) < len(classes) for c in codes):
        raise ModelFileError(
            f"{path}: its classes {list(codes)} are not codes of run {run['run_id']}'s "
            f"{len(classes)} classes"
        )
    return model
