"""Reading docker/: the compose file with its variables filled in as compose fills them, the
Dockerfile's instructions, the ignore file's rules, and the tools that check them (each None
where it is not installed, so the tests that need it skip)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
COMPOSE_FILE = DOCKER / "compose.yaml"
PROXY_FILE = DOCKER / "compose.proxy.yaml"
S3_FILE = DOCKER / "compose.s3.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
IGNORE_FILE = DOCKER / "Dockerfile.dockerignore"
HEALTHCHECK_SCRIPT = DOCKER / "healthcheck.py"
TERRAINLOG = Path(sys.executable).with_name("terrainlog")

_VARIABLE = re.compile(
    r"\$(?:\$|\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<op>:?[-?])?(?P<arg>[^}]*)\})"
)


class MissingVariableError(Exception):
    """A `${NAME:?message}` whose variable has no value."""


def interpolate(value: Any, env: dict[str, str]) -> Any:
    """`value` (a compose document or part of one) with `${NAME}`, `${NAME:-default}`,
    `${NAME-default}`, `${NAME:?message}` and `$$` replaced as compose does."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value
    return _VARIABLE.sub(lambda m: _substitute(m, env), value)


def _substitute(match: re.Match[str], env: dict[str, str]) -> str:
    if match.group(0) == "$$":
        return "$"
    name, op, arg = match.group("name"), match.group("op") or "", match.group("arg")
    given = env.get(name)
    empty = given is None or (op.startswith(":") and given == "")
    if op.endswith("-"):
        return arg if empty else str(given)
    if op.endswith("?"):
        if empty:
            raise MissingVariableError(f"{name}: {arg}")
        return str(given)
    return given or ""


class RESET:
    """Compose's `!reset` in an override file: the key is dropped from the merged model."""


class _ComposeLoader(yaml.SafeLoader):
    """YAML with compose's `!reset` and `!override` tags."""


_ComposeLoader.add_constructor("!reset", lambda _loader, _node: RESET)
_ComposeLoader.add_constructor(
    "!override", lambda loader, node: loader.construct_object(node, deep=True)
)


def compose_document(env: dict[str, str], *overrides: Path) -> dict[str, Any]:
    """docker/compose.yaml with its variables filled in from `env`, the `<<` merges done, and
    each override file merged over it as compose merges services (mappings by key, a
    command replaced, `!reset` dropping a key)."""
    merged: dict[str, Any] = interpolate(yaml.load(COMPOSE_FILE.read_text(), _ComposeLoader), env)
    for override in overrides:
        layer = interpolate(yaml.load(override.read_text(), _ComposeLoader), env)
        for name, service in layer.get("services", {}).items():
            base = merged["services"].setdefault(name, {})
            for key, value in service.items():
                if value is RESET:
                    base.pop(key, None)
                elif isinstance(value, dict) and isinstance(base.get(key), dict):
                    base[key] = base[key] | value
                else:
                    base[key] = value
    return merged


def compose_binary() -> list[str] | None:
    """The compose command line: the binary the compose-go package ships (its `docker-compose`
    script drops the exit status, so it is called directly), else `docker compose`."""
    try:
        import compose  # type: ignore[import-untyped]

        where = getattr(compose, "__file__", None)  # another package may own the name
        binary = Path(where).with_name("docker-compose") if where else None
        if binary is not None and binary.is_file():
            return [str(binary)]
    except ImportError:
        pass
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, check=False)
        if probe.returncode == 0:
            return ["docker", "compose"]
    return None


def compose_schema() -> dict[str, Any] | None:
    """The compose-spec JSON schema that the compose binary validates files with (compose-go
    embeds it: read from the binary, so it is the very schema `compose config` applies)."""
    binary = compose_binary()
    if binary is None or len(binary) != 1:
        return None
    data = Path(binary[0]).read_bytes()
    at = data.find(b'"$id": "compose_spec.json"')
    if at < 0:
        return None
    start = data.rfind(b"{\n", 0, at)
    schema, _end = json.JSONDecoder().raw_decode(data[start:].decode("utf-8", "replace"))
    return schema if isinstance(schema, dict) else None


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of docker/Dockerfile, continuation lines joined."""
    joined = re.sub(r"\\\n(\s*#.*\n)*", " ", DOCKERFILE.read_text())
    out = []
    for line in joined.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            word, _, rest = line.strip().partition(" ")
            out.append((word.upper(), " ".join(rest.split())))
    return out


def stages() -> dict[str, list[tuple[str, str]]]:
    """The Dockerfile's instructions by stage name, in order (the last is the default target)."""
    out: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] = []
    for word, rest in dockerfile_instructions():
        if word == "FROM":
            current = []
            out[rest.split()[-1]] = current
        current.append((word, rest))
    return out


def ignored(path: str) -> bool:
    """Whether docker/Dockerfile.dockerignore keeps `path` (relative to the repository) out
    of the build context: the last matching rule wins, a rule matching a folder covers what
    lies in it, `*` stays within one path part and `**` spans any number."""
    rules = [
        line.strip()
        for line in IGNORE_FILE.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    verdict = False
    parts = path.split("/")
    prefixes = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    for rule in rules:
        negated = rule.startswith("!")
        pattern = _rule_regex(rule.removeprefix("!").strip("/"))
        if any(pattern.fullmatch(p) for p in prefixes):
            verdict = not negated
    return verdict


def _rule_regex(rule: str) -> re.Pattern[str]:
    out = ""
    for piece in re.split(r"(\*\*/?|\*|\?)", rule):
        if piece in ("**/", "**"):
            out += "(?:.*/)?" if piece == "**/" else ".*"
        elif piece == "*":
            out += "[^/]*"
        elif piece == "?":
            out += "[^/]"
        else:
            out += re.escape(piece)
    return re.compile(out)
