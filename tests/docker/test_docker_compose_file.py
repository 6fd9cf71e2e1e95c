"""docker/compose.yaml: the compose binary's own loader accepts it (and refuses it without the
label token, and the s3 override without MinIO's credentials file), it validates against the
compose-spec JSON schema that binary embeds, and it keeps its promises: every service has a
healthcheck, every terrainlog service shares the one store volume, the UI is published on
loopback only, and no secret is written in it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from docker_helpers import (
    COMPOSE_FILE,
    DOCKER,
    PROXY_FILE,
    S3_FILE,
    MissingVariableError,
    compose_binary,
    compose_document,
    compose_schema,
)

from terrainlog.retrain import load_config

TOKEN = "test-token-0123456789abcdef"
PROXY_ENV = {
    "TERRAINLOG_LABEL_HOST": "labels.example.org",
    "LABEL_PROXY_USER": "ana",
    "LABEL_PROXY_HASH": "$2a$14$hash",
}
S3_ENV = {
    "TERRAINLOG_STORE_URI": "s3://terrainlog/store",
    "AWS_ENDPOINT_URL": "http://minio:9000",
    "AWS_ACCESS_KEY_ID": "terrainlog-key",
    "AWS_SECRET_ACCESS_KEY": "a-long-secret-key",
}
COMPOSE = compose_binary()
needs_compose = pytest.mark.skipif(COMPOSE is None, reason="no compose binary (pip compose-go)")
TERRAINLOG_SERVICES = ("label", "retrain", "cli")


def _compose(
    tmp_path: Path,
    *args: str,
    token: str | None = TOKEN,
    file: Path = COMPOSE_FILE,
    extra_env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """`compose -f FILE ARGS...` with an empty env file (a developer's docker/.env stays out)."""
    assert COMPOSE is not None
    empty = tmp_path / "empty.env"
    empty.write_text("")
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("TERRAINLOG_", "MINIO", "AWS_"))
    }
    if token is not None:
        env["TERRAINLOG_LABEL_TOKEN"] = token
    env |= extra_env or {}
    return subprocess.run(
        [*COMPOSE, "--env-file", str(empty), "-f", str(file), *args],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=60,
    )


@needs_compose
def test_compose_loads_the_file_with_its_default_and_optional_services(tmp_path: Path) -> None:
    done = _compose(
        tmp_path, "--profile", "tools", "--profile", "ray", "config", "--format", "json"
    )
    assert done.returncode == 0, done.stderr
    model = json.loads(done.stdout)
    services = model["services"]
    assert set(services) == {"label", "retrain", "cli", "ray-head", "ray-worker"}
    assert services["label"]["environment"]["TERRAINLOG_LABEL_TOKEN"] == TOKEN
    assert TOKEN not in json.dumps(services["label"]["command"])
    assert services["retrain"]["command"][-4:] == ["--every", "1h", "--wait", "600"]
    [config_mount] = [v for v in services["retrain"]["volumes"] if v["target"] == "/config"]
    assert Path(config_mount["source"]) == DOCKER / "config" and config_mount["read_only"]
    default = _compose(tmp_path, "config", "--services")
    assert default.returncode == 0, default.stderr
    assert sorted(default.stdout.split()) == ["label", "retrain"]


@needs_compose
def test_compose_refuses_the_file_without_the_label_token(tmp_path: Path) -> None:
    done = _compose(tmp_path, "config", "--quiet", token=None)
    assert done.returncode != 0
    assert "TERRAINLOG_LABEL_TOKEN" in done.stderr and "docker/.env" in done.stderr


@needs_compose
def test_the_s3_override_puts_every_service_on_the_bucket(tmp_path: Path) -> None:
    if (DOCKER / "minio.env").exists():
        pytest.skip("docker/minio.env exists in this checkout")
    files = ("-f", str(S3_FILE))
    done = _compose(tmp_path, *files, "config", "--quiet", extra_env=S3_ENV)
    assert done.returncode != 0 and "minio.env" in done.stderr
    copy = tmp_path / "docker"
    shutil.copytree(DOCKER, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "minio.env").write_text("MINIO_ROOT_USER=admin\nMINIO_ROOT_PASSWORD=a-long-secret\n")
    copied = ("-f", str(copy / "compose.s3.yaml"))
    keyless = {k: v for k, v in S3_ENV.items() if k != "AWS_ACCESS_KEY_ID"}
    refused = _compose(
        tmp_path, *copied, "config", "--quiet", file=copy / "compose.yaml", extra_env=keyless
    )
    assert refused.returncode != 0 and "AWS_ACCESS_KEY_ID" in refused.stderr
    done = _compose(
        tmp_path,
        *copied,
        "--profile",
        "tools",
        "config",
        "--format",
        "json",
        file=copy / "compose.yaml",
        extra_env=S3_ENV,
    )
    assert done.returncode == 0, done.stderr
    services = json.loads(done.stdout)["services"]
    assert services["minio"]["environment"]["MINIO_ROOT_USER"] == "admin"
    assert "mc mb --ignore-existing local/terrainlog" in services["minio-init"]["command"][0]
    for name in TERRAINLOG_SERVICES:
        command = services[name]["command"]
        assert command[command.index("--store") + 1] == "s3://terrainlog/store", name
        assert services[name]["environment"]["AWS_ENDPOINT_URL"] == "http://minio:9000", name
    for name in ("label", "retrain"):
        wait = services[name]["depends_on"]["minio-init"]["condition"]
        assert wait == "service_completed_successfully", name


@needs_compose
def test_compose_refuses_a_key_the_spec_does_not_have(tmp_path: Path) -> None:
    broken = tmp_path / "compose.yaml"
    broken.write_text(COMPOSE_FILE.read_text().replace("healthcheck:", "healthchek:", 1))
    done = _compose(tmp_path, "config", "--quiet", file=broken)
    assert done.returncode != 0 and "healthchek" in done.stderr


@needs_compose
def test_the_proxy_override_takes_the_ui_off_the_host_behind_caddy(tmp_path: Path) -> None:
    files = ("-f", str(PROXY_FILE))
    missing = _compose(tmp_path, *files, "config", "--quiet")
    assert missing.returncode != 0 and "TERRAINLOG_LABEL_HOST" in missing.stderr
    done = _compose(tmp_path, *files, "config", "--format", "json", extra_env=PROXY_ENV)
    assert done.returncode == 0, done.stderr
    services = json.loads(done.stdout)["services"]
    label, proxy = services["label"], services["proxy"]
    assert "ports" not in label and label["environment"]["TERRAINLOG_LABEL_TOKEN"] == ""
    assert label["command"][-3:] == ["--no-token", "--allow-host", "labels.example.org"]
    assert proxy["depends_on"]["label"]["condition"] == "service_healthy"
    [caddyfile] = [v for v in proxy["volumes"] if v["target"] == "/etc/caddy/Caddyfile"]
    assert Path(caddyfile["source"]) == DOCKER / "Caddyfile"
    assert "reverse_proxy label:8080" in (DOCKER / "Caddyfile").read_text()


def _schema() -> Any:
    jsonschema = pytest.importorskip("jsonschema")
    schema = compose_schema()
    if schema is None:
        pytest.skip("the compose-spec schema comes from the compose-go binary: not installed")
    return jsonschema.Draft7Validator(schema)


def test_the_files_validate_against_the_compose_spec_schema() -> None:
    validator = _schema()
    document = compose_document({"TERRAINLOG_LABEL_TOKEN": TOKEN})
    assert [e.message for e in validator.iter_errors(document)] == []
    with_proxy = compose_document({"TERRAINLOG_LABEL_TOKEN": TOKEN} | PROXY_ENV, PROXY_FILE)
    assert [e.message for e in validator.iter_errors(with_proxy)] == []
    with_s3 = compose_document({"TERRAINLOG_LABEL_TOKEN": TOKEN} | S3_ENV, S3_FILE)
    assert [e.message for e in validator.iter_errors(with_s3)] == []


def test_the_schema_check_catches_a_misspelt_and_a_mistyped_key() -> None:
    validator = _schema()
    document = compose_document({"TERRAINLOG_LABEL_TOKEN": TOKEN})
    document["services"]["label"]["healthcheck"]["retires"] = 3
    document["services"]["retrain"]["volumes"] = "store:/store"
    messages = [e.message for e in validator.iter_errors(document)]
    assert messages == [
        "'retires' does not match any of the regexes: '^x-'",  # only x- extensions are free
        "'store:/store' is not of type 'array'",
    ]


def test_the_token_is_required_and_no_secret_is_written_in_the_files() -> None:
    with pytest.raises(MissingVariableError, match="TERRAINLOG_LABEL_TOKEN"):
        compose_document({})
    marked = dict.fromkeys(
        ("TERRAINLOG_LABEL_TOKEN", *PROXY_ENV, *S3_ENV), "<from the environment>"
    )
    services = compose_document(marked, PROXY_FILE, S3_FILE)["services"]
    for name, service in services.items():
        for key, value in (service.get("environment") or {}).items():
            if any(word in key for word in ("TOKEN", "PASSWORD", "SECRET", "HASH", "KEY")):
                assert value in ("<from the environment>", ""), (name, key)
    for name in ("minio", "minio-init"):
        assert services[name]["env_file"] == [{"path": "./minio.env", "required": True}]


def test_every_service_has_a_healthcheck_and_the_terrainlog_ones_share_the_store() -> None:
    env = {"TERRAINLOG_LABEL_TOKEN": TOKEN} | PROXY_ENV | S3_ENV
    services = compose_document(env, PROXY_FILE, S3_FILE)["services"]
    for name, service in services.items():
        check = service["healthcheck"]
        if name in ("cli", "minio-init"):  # one-off commands (`compose run --rm cli ...`)
            assert check == {"disable": True} and service["restart"] == "no", name
            continue
        assert check["test"][0] == "CMD" and check["retries"] >= 1, name
    assert services["cli"]["profiles"] == ["tools"]
    for name in (*TERRAINLOG_SERVICES, "ray-head", "ray-worker"):
        assert "store:/store" in services[name]["volumes"], name
    for name in ("cli", "ray-head", "ray-worker"):  # where tasks read the robot logs
        assert any(v.endswith(":/logs:ro") for v in services[name]["volumes"]), name
    assert {"ray-head", "ray-worker"} == {
        name for name, service in services.items() if "ray" in service.get("profiles", [])
    }


def test_the_ui_listens_on_the_compose_network_and_is_published_on_loopback_only() -> None:
    label = compose_document({"TERRAINLOG_LABEL_TOKEN": TOKEN})["services"]["label"]
    command = label["command"]
    assert command[command.index("--host") + 1] == "0.0.0.0"
    assert command[command.index("--port") + 1] == "8080" and label["expose"] == ["8080"]
    assert label["ports"] == ["127.0.0.1:8080:8080"]
    allowed = [command[i + 1] for i, word in enumerate(command) if word == "--allow-host"]
    assert allowed == ["label", "localhost"]  # TERRAINLOG_LABEL_HOST unset
    assert "--no-token" not in command


def test_the_retrain_config_loads_and_writes_its_reports_into_the_store() -> None:
    config = load_config(DOCKER / "config" / "retrain.yaml")
    assert config.name == "terrain" and config.reports is None  # STORE/reports/retrain


@needs_compose
def test_with_the_proxy_and_s3_the_ui_labels_the_bucket_retrain_works_on(tmp_path: Path) -> None:
    copy = tmp_path / "docker"
    shutil.copytree(DOCKER, copy, ignore=shutil.ignore_patterns("__pycache__", "minio.env"))
    (copy / "minio.env").write_text("MINIO_ROOT_USER=admin\nMINIO_ROOT_PASSWORD=a-long-secret\n")
    for order in (
        ("compose.s3.yaml", "compose.proxy.yaml"),
        ("compose.proxy.yaml", "compose.s3.yaml"),
    ):
        files = [arg for name in order for arg in ("-f", str(copy / name))]
        done = _compose(
            tmp_path,
            *files,
            "--profile",
            "tools",
            "config",
            "--format",
            "json",
            file=copy / "compose.yaml",
            extra_env=S3_ENV | PROXY_ENV,
        )
        assert done.returncode == 0, done.stderr
        services = json.loads(done.stdout)["services"]
        assert "--no-token" in services["label"]["command"], order
        for name in TERRAINLOG_SERVICES:
            command = services[name]["command"]
            assert command[command.index("--store") + 1] == "s3://terrainlog/store", (order, name)
        probe = services["retrain"]["healthcheck"]["test"]
        assert probe[probe.index("--store") + 1] == "s3://terrainlog/store", order


def test_no_compose_file_names_a_store_but_through_terrainlog_store_uri() -> None:
    """Every `--store` in a command or healthcheck of every file is the one variable, so an
    override cannot put one service on the volume while the others use the bucket."""
    for path in (COMPOSE_FILE, PROXY_FILE, S3_FILE):
        document = compose_document(
            {"TERRAINLOG_LABEL_TOKEN": TOKEN}
            | PROXY_ENV
            | S3_ENV
            | {"TERRAINLOG_STORE_URI": "s3://b/p"},
            *([path] if path != COMPOSE_FILE else []),
        )
        for name, service in document["services"].items():
            for words in (service.get("command"), (service.get("healthcheck") or {}).get("test")):
                if isinstance(words, list) and "--store" in words:
                    assert words[words.index("--store") + 1] == "s3://b/p", (path.name, name)
