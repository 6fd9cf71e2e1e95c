"""The red-team of issue 24 kept as tests: hostile user files of every class (file patterns,
YAML profiles and --param values, JSON headers of model files, special files wherever they
lie) give a one-line error or are read, within a time limit, and never a traceback.

Each class of trust_cases.py runs in a process of its own under a limit, which is the
failure signal for a hang (the case that started and never ended is named); the CLI cases
run `terrainlog` itself the same way. A few seconds each: part of the default suite.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
LIMIT_S = 120  # each class takes seconds; a hang runs into this


def _classes(kind: str, work: Path) -> dict[str, tuple[str, str]]:
    try:
        done = subprocess.run(
            [sys.executable, str(HERE / "trust_cases.py"), kind, str(work)],
            capture_output=True,
            text=True,
            timeout=LIMIT_S,
            check=False,
        )
        out = done.stdout
    except subprocess.TimeoutExpired as exc:
        text = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or ""
        started = [line for line in text.splitlines() if line.startswith("START ")]
        pytest.fail(f"{kind}: hung past {LIMIT_S} s in {started[-1] if started else '?'}")
    assert done.returncode == 0, done.stderr[-3000:]
    outcomes: dict[str, tuple[str, str]] = {}
    for line in out.splitlines():
        if line.startswith("END "):
            _, name, outcome, *detail = line.split(" ", 3)
            outcomes[name] = (outcome, detail[0] if detail else "")
    started = [line[6:] for line in out.splitlines() if line.startswith("START ")]
    assert len(outcomes) == len(started), f"{kind}: died in {started[-1]}"
    tracebacks = {n: d for n, (o, d) in outcomes.items() if o == "traceback"}
    assert not tracebacks, f"{kind}: {len(tracebacks)} tracebacks, the first: {tracebacks}"
    return outcomes


def test_file_patterns_never_backtrack(tmp_path: Path) -> None:
    """Patterns that passed `profile check` and hung ingest now match in linear time (RE2);
    a backreference, which no linear engine matches, is refused when the profile is read."""
    outcomes = _classes("patterns", tmp_path)
    assert len(outcomes) > 300
    assert outcomes["pattern-0:'(?P<run>(a|a)*)\\\\.csv'"][0] == "ok"
    assert outcomes["pattern-1:'.*.*.*.*.*.*.*.*.*.*=(?P<run>\\\\d+)\\\\.csv'"][0] == "ok"
    outcome, detail = outcomes["pattern-2:'(?P<run>(?:a|aa|aaa|b?a)*)(?P=run)'"]
    assert outcome == "error" and "csv.files.imu.pattern: uses a backreference" in detail
    (lookahead,) = [o for n, o in outcomes.items() if n.endswith(":'(?P<run>(?=a))'")]
    assert lookahead[0] == "error" and "a lookahead or lookbehind" in lookahead[1]


def test_yaml_within_a_budget(tmp_path: Path) -> None:
    outcomes = _classes("yaml", tmp_path)
    for name in ("laughs-9x9", "laughs-20x4", "laughs-inside-a-profile", "recursive-anchor"):
        for where in ("profile", "param"):
            outcome, detail = outcomes[f"{where}-{name}"]
            assert outcome == "error" and "aliases expand to more than 100,000" in detail
    for n in (1000, 5000, 100000):
        assert "nested more than 64 levels deep" in outcomes[f"profile-nested-[-{n}"][1]
        assert "nested more than 64 levels deep" in outcomes[f"profile-nested-{{-{n}"][1]
    top = outcomes["profile-duplicate-top"][1]
    assert "key 'name' given twice in one mapping (first on line 4)" in top
    deep = outcomes["profile-duplicate-deep"][1]
    assert "line 19: key 'required' given twice in one mapping (first on line 18)" in deep
    config = outcomes["retrain-config-laughs"]
    assert config[0] == "error" and "retrain.yaml: not valid YAML (line 1: its aliases" in config[1]
    bag = outcomes["rosbag2-metadata-laughs"]
    assert bag[0] == "error" and "metadata.yaml: not valid YAML: line 1" in bag[1]
    assert outcomes["profile-python-tag"][0] == "error"
    assert "a value cannot be read" in outcomes["profile-huge-int"][1]
    assert outcomes["param-'[1'"] == (
        "error",
        "--param length_m: cannot read the value '[1': line 1, column 3: expected ',' or ']', "
        "but got '<stream end>' (while parsing a flow sequence)",
    )


def test_json_headers_of_model_files_are_bounded(tmp_path: Path) -> None:
    outcomes = _classes("json", tmp_path)
    assert {o for o, _ in outcomes.values()} == {"error"}  # none is a model
    for n in (1000, 100000):
        assert "its JSON header nests" in outcomes[f"header-nested-{n}"][1]
        assert "its description nests" in outcomes[f"description-nested-{n}"][1]
    assert "not trust" in outcomes["description-untrusted"][1]


def test_special_files_are_refused_wherever_they_lie(tmp_path: Path) -> None:
    """FIFOs, devices, /proc, /sys, dangling and looping links, as run files (both roles), a
    path given, bags beside a good one, a rosbag2 folder's metadata.yaml, a profile and a
    model file: each an error naming it, none opened (a FIFO or /proc/kmsg would block)."""
    outcomes = _classes("special", tmp_path)
    for name, (outcome, _) in outcomes.items():
        if name.endswith("-folder"):  # a folder named like a file is no file: not read
            continue
        assert outcome == "error", f"{name}: accepted"
    for role in ("imu", "pro"):
        for target, words in (
            ("fifo", "a FIFO, not a regular file"),
            ("/proc/kmsg", "lies in /proc (resolves to /proc/kmsg)"),
            ("/proc/self/status", "lies in /proc (resolves to /proc/"),
            ("/dev/zero", "lies in /dev (resolves to /dev/zero)"),
            ("/sys/kernel/uevent_seqnum", "lies in /sys"),
        ):
            detail = outcomes[f"csv-{role}-{target}"][1]
            assert f"ASPHALT/{role}_00.csv: {words}" in detail, detail
    assert "x.mcap: a FIFO" in outcomes["bag-fifo"][1]
    assert "metadata.yaml: lies in /proc" in outcomes["rosbag2-metadata-/proc/kmsg"][1]
    assert "m.skops: resolves to /dev/zero, not a model file" in outcomes["model-/dev/zero"][1]
    assert "m.skops: not a regular file" in outcomes["model-fifo"][1]
    assert "p.yaml: not a regular file" in outcomes["profile-/proc/self/status"][1]


# --- the CLI, as the red-team drove it ---------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(
            [sys.executable, "-m", "terrainlog", *args],
            capture_output=True,
            text=True,
            timeout=LIMIT_S,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"terrainlog {' '.join(args)[:200]}: hung past {LIMIT_S} s")


def _one_line_error(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode == 1, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("terrainlog: error:")]
    assert errors, done.stderr
    return errors[0]


PATTERN_NAMES = [
    (r"(?P<run>(a|a)*)\.csv", "a" * 200 + "!.csv"),
    (r".*.*.*.*.*.*.*.*.*.*=(?P<run>\d+)\.csv", "=" * 200 + "x.csv"),
]


@pytest.mark.parametrize(("pattern", "name"), PATTERN_NAMES)
def test_ingest_with_a_backtracking_pattern_ends(tmp_path: Path, pattern: str, name: str) -> None:
    """Both patterns pass `profile check`; ingest of a folder holding such a name hung."""
    text = (HERE.parents[1] / "terrainlog/profiles/builtin/husky-borealtc.yaml").read_text()
    quoted = "'" + pattern + "'"
    profile = tmp_path / "p.yaml"
    profile.write_text(text.replace(r"'imu_(?P<run>\d+)\.csv'", quoted))
    check = _cli("profile", "check", str(profile))
    assert check.returncode == 0, check.stderr
    data = tmp_path / "data" / "ASPHALT"
    data.mkdir(parents=True)
    (data / name).write_text("time,wx\n0,0\n")
    store = tmp_path / "store"
    done = _cli("ingest", str(data.parent), "--profile", str(profile), "--store", str(store))
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert f"FAILED data: {data.parent}: no CSV file in it matches" in done.stderr


def test_profile_check_of_a_billion_laughs_profile(tmp_path: Path) -> None:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    path = tmp_path / "laughs.yaml"
    path.write_text("\n".join(lines) + "\n")
    error = _one_line_error(_cli("profile", "check", str(path)))
    assert error.startswith(f"terrainlog: error: {path}: (yaml): not valid YAML: line 1: its ")
    assert "aliases expand to more than 100,000 values" in error


def test_profile_check_of_5000_nested_brackets(tmp_path: Path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_text("channels: " + "[" * 5000)
    error = _one_line_error(_cli("profile", "check", str(path)))
    assert error == (
        f"terrainlog: error: {path}: (yaml): not valid YAML: line 1: nested more than 64 "
        "levels deep"
    )


def test_profile_check_names_a_duplicate_key_and_its_line(tmp_path: Path) -> None:
    text = (HERE.parents[1] / "terrainlog/profiles/builtin/husky-borealtc.yaml").read_text()
    path = tmp_path / "twice.yaml"
    path.write_text(text.replace("rate_hz: 100\n", "rate_hz: 100\nrate_hz: 50\n"))
    error = _one_line_error(_cli("profile", "check", str(path)))
    assert "key 'rate_hz' given twice in one mapping (first on line 9); remove one" in error


def test_segment_param_that_is_not_yaml(tmp_path: Path) -> None:
    done = _cli("segment", "--kind", "patch", "--param", "length_m=[1", "--store", str(tmp_path))
    error = _one_line_error(done)
    assert error.startswith("terrainlog: error: --param length_m: cannot read the value '[1'")


def test_a_busy_port_is_an_error_and_port_0_picks_a_free_one() -> None:
    """`label --port P` with P taken served on P+1 without a word."""
    from terrainlog.errors import TerrainlogError
    from terrainlog.label_ui.attach import start_guarded
    from terrainlog.label_ui.guard import Guard

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(TerrainlogError, match=f"port {port} on 127.0.0.1 is in use"):
            start_guarded(Guard("127.0.0.1", token="t"), host="127.0.0.1", port=port)
    server = start_guarded(Guard("127.0.0.1", token="t"), host="127.0.0.1", port=0)
    try:
        assert server.get_port() > 0
        with socket.create_connection(("127.0.0.1", server.get_port()), timeout=5):
            pass
    finally:
        server.stop()
