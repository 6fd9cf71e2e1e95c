"""deploy/terrainlog-retrain.service: its sandbox keeps what a retrain writes (the store, the
config's reports folder, the caches) writable and the rest read-only, leaves W+X memory
allowed for numba's and torch's JIT, and `systemd-analyze` accepts the unit and the timer
(`verify`) and rates the service's exposure low (`security --offline`; skipped where
systemd-analyze is absent or too old for an offline review)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from docker_helpers import REPO, TERRAINLOG

DEPLOY = REPO / "deploy"
SERVICE = DEPLOY / "terrainlog-retrain.service"
TIMER = DEPLOY / "terrainlog-retrain.timer"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="no systemd-analyze (apt systemd)")
EXPOSURE = re.compile(r"Overall exposure level for \S+: (\d+\.\d+) (\w+)")


def _settings(text: str) -> dict[str, list[str]]:
    """[Service]'s settings: every value of each key, in order (systemd allows repeats)."""
    out: dict[str, list[str]] = {}
    section = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line
        elif section == "[Service]":
            key, _, value = line.partition("=")
            out.setdefault(key, []).append(value)
    return out


SETTINGS = _settings(SERVICE.read_text())


def _one(key: str) -> str:
    [value] = SETTINGS[key]
    return value


def test_the_unit_is_sandboxed_with_the_usual_keys() -> None:
    for key, value in {
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "PrivateTmp": "yes",
        "PrivateDevices": "yes",
        "ProtectHome": "yes",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectKernelLogs": "yes",
        "ProtectControlGroups": "yes",
        "LockPersonality": "yes",
        "RestrictNamespaces": "yes",
        "RestrictSUIDSGID": "yes",
        "CapabilityBoundingSet": "",
        "SystemCallArchitectures": "native",
    }.items():
        assert _one(key) == value, key
    assert SETTINGS["SystemCallFilter"][0] == "@system-service"
    families = set(_one("RestrictAddressFamilies").split())
    assert families == {"AF_UNIX", "AF_INET", "AF_INET6"}  # s3:// stores, Ray, hooks
    # numba (MiniRocket) and torch's oneDNN make memory executable after writing it.
    assert "MemoryDenyWriteExecute" not in SETTINGS
    assert "MemoryDenyWriteExecute=yes: numba" in SERVICE.read_text()


def test_what_a_retrain_writes_is_writable() -> None:
    """The store, the config's reports folder and the caches: under ProtectSystem=strict
    nothing else is, so each must be named."""
    writable = [Path(p.removeprefix("-")) for p in _one("ReadWritePaths").split()]
    env = dict(e.split("=", 1) for e in SETTINGS["Environment"])
    store = Path(env["TERRAINLOG_STORE"])
    assert store in writable
    argv = _one("ExecStart").split()
    config = Path(argv[argv.index("--config") + 1])
    assert config.parent == Path(_one("WorkingDirectory"))
    reports = yaml.safe_load((DEPLOY / "retrain.yaml").read_text())["reports"]
    assert config.parent / reports in writable  # `reports:` is relative to the config
    cache = Path("/var/cache") / _one("CacheDirectory")
    for key in ("XDG_CACHE_HOME", "NUMBA_CACHE_DIR", "MPLCONFIGDIR"):
        assert Path(env[key]).is_relative_to(cache), key


def _runnable_copy(tmp_path: Path) -> Path:
    """The unit and timer in `tmp_path`, ExecStart's program this environment's terrainlog
    (verify checks that it exists and is executable)."""
    text = SERVICE.read_text()
    program = _one("ExecStart").split()[0]
    (tmp_path / SERVICE.name).write_text(text.replace(program, str(TERRAINLOG)))
    shutil.copy(TIMER, tmp_path / TIMER.name)
    return tmp_path / SERVICE.name


@needs_analyze
def test_systemd_analyze_verifies_the_unit_and_its_timer(tmp_path: Path) -> None:
    assert ANALYZE is not None
    service = _runnable_copy(tmp_path)
    done = subprocess.run(
        [ANALYZE, "verify", str(service), str(tmp_path / TIMER.name)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert done.returncode == 0 and done.stderr.strip() == "", done.stderr


def _security(unit: Path) -> tuple[int, float, str]:
    assert ANALYZE is not None
    done = subprocess.run(
        [ANALYZE, "security", "--offline=yes", "--threshold=20", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    if "--offline" in done.stderr and "unrecognized" in done.stderr:
        pytest.skip("this systemd-analyze has no --offline review (systemd < 250)")
    found = EXPOSURE.search(done.stdout + done.stderr)
    assert found is not None, done.stdout + done.stderr
    return done.returncode, float(found.group(1)), found.group(2)


@needs_analyze
def test_systemd_analyze_rates_the_service_ok_and_would_not_without_its_sandbox(
    tmp_path: Path,
) -> None:
    status, exposure, verdict = _security(_runnable_copy(tmp_path))
    assert status == 0 and exposure <= 2.0 and verdict == "OK", (exposure, verdict)
    bare = tmp_path / "bare" / SERVICE.name
    bare.parent.mkdir()
    text = SERVICE.read_text()
    bare.write_text(text[: text.index("# ---- sandbox")])
    status, exposure, verdict = _security(bare)
    assert status != 0 and exposure > 9 and verdict == "UNSAFE", (exposure, verdict)
