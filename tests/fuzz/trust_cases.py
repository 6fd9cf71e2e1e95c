"""The red-team's classes of hostile user files (issue 24), as seeded cases run in one process
per class: `python trust_cases.py CLASS WORKDIR` prints one line per case,

    START <case>
    END <case> <outcome> <detail>

where outcome is `ok` (accepted), `error` (a TerrainlogError: the one-line error a user sees)
or `traceback` (anything else: a bug). test_fuzz_trust.py runs each class under a time limit,
so a hang shows as the last case that started and never ended.

Classes: patterns (file patterns of profiles against long adversarial names), yaml (profile
texts: alias bombs, deep nesting, duplicate keys, tags, byte damage), json (safetensors model
files with hostile JSON headers), special (FIFOs, devices, /proc and /sys, links to them and
dangling links, as run files, bags, rosbag2 parts, profiles and model files).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import struct
import sys
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

SEED = 20261224
REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "data" / "sample" / "borealtc"
HUSKY = REPO / "terrainlog" / "profiles" / "builtin" / "husky-borealtc.yaml"

Case = tuple[str, Callable[[], Any]]


def run(cases: Iterator[Case]) -> None:
    from terrainlog.errors import TerrainlogError

    for given, case in cases:
        name = "".join(c if c.isprintable() and not c.isspace() else "_" for c in given)
        print(f"START {name}", flush=True)
        try:
            case()
            outcome, detail = "ok", ""
        except TerrainlogError as exc:
            outcome, detail = "error", str(exc).replace("\n", " | ")
        except Exception:
            outcome, detail = "traceback", traceback.format_exc().replace("\n", " | ")
        print(f"END {name} {outcome} {detail[:2000]}", flush=True)


# --- patterns ----------------------------------------------------------------------------------

ISSUE_PATTERNS = [
    r"(?P<run>(a|a)*)\.csv",
    r".*.*.*.*.*.*.*.*.*.*=(?P<run>\d+)\.csv",
    r"(?P<run>(?:a|aa|aaa|b?a)*)(?P=run)",
]
ATOMS = ["a", "b", ".", r"\d", "[a-z]", "(a|a)", "(a|aa)", "(?:a|b?a)", "=", r"\w", "(?:.*)"]
QUANTIFIERS = ["*", "+", "?", "{2,}", "{0,40}", "*?", ""]
EXTRAS = [
    "(?P=run)", r"\1", "(?=a)", "(?!a)", "(?<=a)", "(?<!a)", "(?>a)", "a*+", "a{1000}{1000}",
    "(", ")", "[", "(?P<run>a)", "(?P<x", r"\Z", "(?i)", "(?s:.)", "\x00", "é", "{,5}",
]  # fmt: skip
NAMES = [
    "a" * 240 + "!.csv",
    "=" * 240 + "x.csv",
    "ab" * 120 + "!.csv",
    "a" * 250 + ".csv",
    "baaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa!",
    "imu_00.csv",
    "x" * 5000,
]


def _term(rng: random.Random, depth: int) -> str:
    if depth > 0 and rng.random() < 0.4:
        inner = "".join(_term(rng, depth - 1) for _ in range(rng.randint(1, 3)))
        if rng.random() < 0.3:
            inner += "|" + _term(rng, depth - 1)
        body = f"(?:{inner})"
    else:
        body = rng.choice(ATOMS)
    return body + rng.choice(QUANTIFIERS)


def _random_pattern(rng: random.Random) -> str:
    parts = [_term(rng, 3) for _ in range(rng.randint(1, 6))]
    if rng.random() < 0.25:
        parts.insert(rng.randrange(len(parts) + 1), rng.choice(EXTRAS))
    return f"(?P<run>{''.join(parts)})" + rng.choice([r"\.csv", "", "(?P=run)"])


def _profile_with(pattern: str) -> str:
    text = HUSKY.read_text()
    quoted = "'" + pattern.replace("'", "''") + "'"
    return text.replace(r"'imu_(?P<run>\d+)\.csv'", quoted).replace(
        r"'pro_(?P<run>\d+)\.csv'", quoted.replace("(?P<run>", "(?P<run>", 1)
    )


def _pattern_case(work: Path, i: int, pattern: str) -> Callable[[], Any]:
    def case() -> None:
        from terrainlog.ingest.sources import _match_role
        from terrainlog.profiles import load_profile

        path = work / f"pattern-{i}.yaml"
        path.write_text(_profile_with(pattern))
        profile = load_profile(path)
        for name in NAMES:
            _match_role(profile, name)

    return case


def pattern_cases(work: Path) -> Iterator[Case]:
    rng = random.Random(f"{SEED}-patterns")
    patterns = ISSUE_PATTERNS + [_random_pattern(rng) for _ in range(300)]
    patterns += [f"(?P<run>{x})" for x in EXTRAS] + ["(?P<run>a)" + "a?" * 900 + "a" * 90]
    for i, pattern in enumerate(patterns):
        yield f"pattern-{i}:{pattern!r}", _pattern_case(work, i, pattern)


# --- yaml --------------------------------------------------------------------------------------


def _laughs(levels: int, width: int) -> str:
    lines = ['a0: &a0 ["lol"]']
    for level in range(1, levels):
        refs = ", ".join([f"*a{level - 1}"] * width)
        lines.append(f"a{level}: &a{level} [{refs}]")
    return "\n".join(lines) + "\n"


def _yaml_texts(rng: random.Random) -> Iterator[tuple[str, str]]:
    husky = HUSKY.read_text()
    yield "laughs-9x9", _laughs(9, 9)
    yield "laughs-20x4", _laughs(20, 4)
    yield "laughs-inside-a-profile", husky + "\n" + _laughs(12, 6).replace("a0:", "z0:", 1)
    yield "recursive-anchor", "a: &a [*a]\n"
    for n in (100, 1000, 5000, 100_000):
        yield f"nested-[-{n}", "[" * n
        yield f"nested-{{-{n}", "{a: " * n
        yield f"nested-block-{n // 100}", "".join(f"{' ' * i}k:\n" for i in range(n // 100))
    yield "duplicate-top", husky + "name: twice\n"
    yield "duplicate-deep", husky.replace("      required: false\n", "      required: false\n" * 2)
    yield "python-tag", "name: !!python/object/apply:os.system ['true']\n"
    yield "unknown-tag", "name: !custom x\n"
    yield "huge-int", "rate_hz: " + "9" * 5000 + "\n"
    yield "huge-float", "rate_hz: 1e99999\n"
    yield "nul", "name: a\x00b\n"
    yield "control", "name: a\x06b\n"
    yield "multiple-docs", husky + "\n---\n" + husky
    yield "merge-keys", "x: &x {k: 1}\ny:\n  <<: *x\n  k: 2\n"
    yield "empty", ""
    yield "long-line", "name: " + "x" * 200_000 + "\n"
    for i in range(120):
        data = bytearray(husky.encode())
        for _ in range(rng.randint(1, 12)):
            at = rng.randrange(len(data))
            data[at] = (
                rng.choice(b"[]{}&*!|>:-,'\"\t\n #%@`")
                if rng.random() < 0.7
                else rng.randrange(256)
            )
        yield f"bytes-{i}", data.decode("utf-8", "replace")


def yaml_cases(work: Path) -> Iterator[Case]:
    rng = random.Random(f"{SEED}-yaml")
    for i, (name, text) in enumerate(_yaml_texts(rng)):
        path = work / f"yaml-{i}.yaml"

        def case(path: Path = path, text: str = text) -> None:
            from terrainlog.profiles import load_profile

            path.write_text(text)
            load_profile(path)

        yield f"profile-{name}", case

        def param(text: str = text) -> None:
            from terrainlog.segment.spec import parse_params, parse_spec

            parse_spec({"kind": "patch", **parse_params({"length_m": text[:20_000]})})

        yield f"param-{name}", param

    def laughing_bag() -> None:
        from bags import write_rosbag2

        bag = write_rosbag2(work / "laughing_bag", "mcap")
        (bag / "metadata.yaml").write_text(
            (bag / "metadata.yaml").read_text() + _laughs(9, 9).replace("a0:", "x0:", 1)
        )
        _ingest([bag], "ros2-generic", work / "laughing-store")

    yield "rosbag2-metadata-laughs", laughing_bag

    def laughing_retrain_config() -> None:
        from terrainlog.retrain.config import load_config

        path = work / "retrain.yaml"
        path.write_text(_laughs(9, 9))
        load_config(path)

    yield "retrain-config-laughs", laughing_retrain_config
    for text in ("[1", "{a: [1, 2", "&a [*a]", "*x", "!!python/name:os.system", "'", "- - -"):
        yield f"param-{text!r}", lambda text=text: _param(text)


def _param(text: str) -> None:
    from terrainlog.segment.spec import parse_params, parse_spec

    parse_spec({"kind": "patch", **parse_params({"length_m": text})})


# --- json headers of model files ----------------------------------------------------------------


def _safetensors(header: bytes, body: bytes = b"") -> bytes:
    return struct.pack("<Q", len(header)) + header + body


def _description(payload: str) -> bytes:
    return json.dumps({"__metadata__": {"terrainlog": payload}}).encode()


def _json_files(rng: random.Random) -> Iterator[tuple[str, bytes]]:
    good = {"format": "terrainlog-network", "version": 1, "estimator": "sailr-cnn"}
    for n in (10, 100, 1000, 100_000):
        yield f"header-nested-{n}", _safetensors(b'{"a": ' + b"[" * n + b"]" * n + b"}")
        yield f"header-open-{n}", _safetensors(b'{"a": ' + b"[" * n)
        nested = json.dumps({**good, "params": "@"}).replace('"@"', "[" * n + "]" * n)
        yield f"description-nested-{n}", _safetensors(_description(nested))
        yield f"description-objects-{n}", _safetensors(_description('{"a":' * n + "1" + "}" * n))
    yield "header-list", _safetensors(b"[1, 2, 3]")
    yield "header-brackets-in-strings", _safetensors(_description(json.dumps({"x": "[" * 5000})))
    yield "header-size-past-end", struct.pack("<Q", 1 << 40) + b"{}"
    yield "header-not-json", _safetensors(b"{not json")
    yield "metadata-not-text", _safetensors(b'{"__metadata__": {"terrainlog": 5}}')
    yield (
        "metadata-missing",
        _safetensors(b'{"w": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}}', b"\0" * 4),
    )
    yield "description-list", _safetensors(_description("[1]"))
    yield "description-other-format", _safetensors(_description(json.dumps({"format": "x"})))
    yield (
        "description-untrusted",
        _safetensors(_description(json.dumps({**good, "estimator": "os.system"}))),
    )
    yield (
        "description-huge-int",
        _safetensors(_description(json.dumps(good)[:-1] + ', "n": ' + "9" * 10_000 + "}")),
    )
    yield "description-good-no-tensors", _safetensors(_description(json.dumps(good)))
    for i in range(40):
        data = bytearray(
            _safetensors(_description(json.dumps({**good, "params": {"a": [1, [2, {"b": 3}]]}})))
        )
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(8, len(data))] = rng.choice(b'[]{}",:\\0123456789')
        yield f"bytes-{i}", bytes(data)


def json_cases(work: Path) -> Iterator[Case]:
    rng = random.Random(f"{SEED}-json")
    for i, (name, data) in enumerate(_json_files(rng)):
        path = work / f"model-{i}.safetensors"

        def case(path: Path = path, data: bytes = data) -> None:
            from terrainlog.models.persist import load_model

            path.write_bytes(data)
            load_model(path, hashlib.sha256(data).hexdigest())

        yield name, case


# --- special files -------------------------------------------------------------------------------

TARGETS = ["fifo", "/dev/zero", "/dev/urandom", "/dev/null", "/proc/kmsg", "/proc/self/status",
           "/proc/self/mem", "/sys/kernel/uevent_seqnum", "dangling", "loop", "folder"]  # fmt: skip


def _make(path: Path, target: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if target == "fifo":
        os.mkfifo(path)
    elif target == "dangling":
        path.symlink_to(path.parent / "nothing-here")
    elif target == "loop":
        path.symlink_to(path)
    elif target == "folder":
        path.mkdir()
    else:
        path.symlink_to(target)


def _ingest(paths: list[Path], profile_name: str, store: Path) -> list[Any]:
    from terrainlog.ingest import discover, ingest
    from terrainlog.profiles import load_profile
    from terrainlog.store import Store

    profile = load_profile(profile_name)
    logs = discover(paths, profile)
    outcomes = ingest(Store.open(store, create=True), logs, profile)
    bad = [o for o in outcomes if o.status == "failed" and "unexpected" in (o.error or "")]
    if bad:
        raise RuntimeError(f"an unexpected error: {bad[0].error}")
    failed = [o for o in outcomes if o.status == "failed"]
    if not failed:
        return outcomes  # "ok": the test says where that is right (a folder, not a file)
    from terrainlog.errors import SourceError

    raise SourceError(failed[0].path, failed[0].error or "")


def special_cases(work: Path) -> Iterator[Case]:
    from bags import write_mcap_cdr

    mcap = write_mcap_cdr(work / "good.mcap")
    for i, target in enumerate(TARGETS):
        for role, other in (("imu", "pro"), ("pro", "imu")):
            run = work / f"csv-{i}-{role}" / "ASPHALT"

            def case(
                run: Path = run, role: str = role, other: str = other, target: str = target
            ) -> None:
                run.mkdir(parents=True)
                shutil.copy(SAMPLE / "ASPHALT" / f"{other}_02.csv", run / f"{other}_00.csv")
                _make(run / f"{role}_00.csv", target)
                _ingest([run.parent], "husky-borealtc", run.parent.parent / "store")

            yield f"csv-{role}-{target}", case

        def given(i: int = i, target: str = target) -> None:
            path = work / f"given-{i}" / "imu_00.csv"
            _make(path, target)
            _ingest([path], "husky-borealtc", work / f"given-{i}-store")

        yield f"given-csv-{target}", given

        def bag(i: int = i, target: str = target) -> None:
            folder = work / f"bag-{i}"
            folder.mkdir()
            shutil.copy(mcap, folder / "good.mcap")
            _make(folder / "x.mcap", target)
            _make(folder / "y.bag", target) if target != "loop" else None
            _ingest([folder], "ros2-generic", work / f"bag-{i}-store")

        yield f"bag-{target}", bag

        def rosbag2_meta(i: int = i, target: str = target) -> None:
            folder = work / f"rosbag2-{i}" / "run"
            folder.parent.mkdir()
            folder.mkdir()
            shutil.copy(mcap, folder / "run_0.mcap")
            _make(folder / "metadata.yaml", target)
            _ingest([folder.parent], "ros2-generic", work / f"rosbag2-{i}-store")

        if target != "folder":
            yield f"rosbag2-metadata-{target}", rosbag2_meta

        def profile(i: int = i, target: str = target) -> None:
            from terrainlog.profiles import load_profile

            path = work / f"profile-{i}" / "p.yaml"
            _make(path, target)
            load_profile(path)

        yield f"profile-{target}", profile

        def model(i: int = i, target: str = target) -> None:
            from terrainlog.models.persist import load_model

            path = work / f"model-{i}" / "m.skops"
            _make(path, target)
            load_model(path, "0" * 64)

        yield f"model-{target}", model


CLASSES: dict[str, Callable[[Path], Iterator[Case]]] = {
    "patterns": pattern_cases,
    "yaml": yaml_cases,
    "json": json_cases,
    "special": special_cases,
}


if __name__ == "__main__":
    sys.path.insert(0, str(REPO / "tests"))
    work = Path(sys.argv[2])
    work.mkdir(parents=True, exist_ok=True)
    run(CLASSES[sys.argv[1]](work))
