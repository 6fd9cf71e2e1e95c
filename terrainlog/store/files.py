"""Where a store's files live: a local folder (a `pathlib.Path`) or an S3 prefix (`BucketPath`).

A store URI is a folder or `s3://bucket/prefix`. `store_location` turns one into a root the
store's code walks with the same few path operations either way (`/`, `name`, `parent`,
`iterdir`, `glob`, `rglob`, `is_file`, `is_dir`, `stat`, `read_bytes`, `read_text`,
`write_text`, `unlink`, `open("rb")`), so that the damage checks, the journal and recovery
are one code for both kinds. What differs is kept in a few functions here, chosen by kind:
an atomic write (`write_atomic`: fsync and rename in a folder, one PUT on S3), removing a
tree, the Delta table location (`delta_location`: the URI and deltalake's storage options)
and the cross-process lock (an flock in a folder, a `Lease` object on S3).

S3 settings come from the environment as boto3 and deltalake read them: AWS_ENDPOINT_URL
(MinIO, moto, any S3-compatible server), AWS_REGION / AWS_DEFAULT_REGION, the credentials
(AWS_ACCESS_KEY_ID / AWS_SECRET_ACCESS_KEY / AWS_SESSION_TOKEN, or AWS_PROFILE and the
shared files). Things that must be local files (staged objects, downloaded objects, the
columnar caches) live under `local_cache()`: $XDG_CACHE_HOME/terrainlog/s3.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import io
import json
import os
import socket
import stat
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from terrainlog.errors import StoreError

__all__ = [
    "LEASE_S",
    "Bucket",
    "BucketPath",
    "Lease",
    "ObjectStat",
    "StorePath",
    "check_bucket",
    "confined",
    "delta_location",
    "is_remote",
    "local_cache",
    "open_regular",
    "read_small",
    "relative",
    "remove_tree",
    "store_location",
    "write_atomic",
]

S3_SCHEME = "s3://"
LEASE_S = 30.0  # a dead holder's lease lapses after this; $TERRAINLOG_S3_LEASE_S overrides


def local_cache() -> Path:
    """The local folder for what an S3 store needs as files: $TERRAINLOG_S3_CACHE, else
    $XDG_CACHE_HOME/terrainlog/s3."""
    if os.environ.get("TERRAINLOG_S3_CACHE"):
        return Path(os.environ["TERRAINLOG_S3_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "terrainlog" / "s3"


@dataclass(frozen=True)
class ObjectStat:
    """What a listing or a HEAD tells of an S3 object (the `os.stat_result` fields used)."""

    st_size: int
    st_mtime_ns: int
    etag: str


@dataclass(frozen=True)
class Bucket:
    """An S3 bucket and the endpoint and region it is reached at (from the environment)."""

    name: str
    endpoint: str | None
    region: str

    @classmethod
    def from_env(cls, name: str) -> Bucket:
        endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
        region = os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION")
        region = region or _profile_region()
        return cls(name, endpoint or None, region or "us-east-1")

    def client(self) -> Any:
        """A boto3 S3 client, one per process (clients are thread-safe but do not survive
        a fork)."""
        key = (os.getpid(), self)
        client = _CLIENTS.get(key)
        if client is None:
            import boto3  # type: ignore[import-untyped]
            from botocore.config import Config  # type: ignore[import-untyped]

            config = Config(
                retries={"max_attempts": 5, "mode": "standard"},
                s3={"addressing_style": "path"} if self.endpoint else {},
                max_pool_connections=16,
            )
            session = boto3.session.Session()
            client = session.client(
                "s3", endpoint_url=self.endpoint, region_name=self.region, config=config
            )
            _CLIENTS[key] = client
        return client

    def storage_options(self) -> dict[str, str]:
        """deltalake's options for this bucket: the endpoint, region and credentials boto3
        resolved (AWS_PROFILE included), and conditional puts for safe concurrent commits."""
        cached = _OPTIONS.get(self)
        if cached is not None and time.monotonic() - cached[0] < OPTIONS_TTL_S:
            return dict(cached[1])
        options = self._resolve_options()
        _OPTIONS[self] = (time.monotonic(), options)
        return dict(options)

    def _resolve_options(self) -> dict[str, str]:
        import boto3

        options = {"AWS_REGION": self.region, "conditional_put": "etag"}
        if self.endpoint:
            options["AWS_ENDPOINT_URL"] = self.endpoint
            if self.endpoint.startswith("http://"):
                options["AWS_ALLOW_HTTP"] = "true"
        credentials = boto3.session.Session().get_credentials()
        if credentials is not None:
            frozen = credentials.get_frozen_credentials()
            options["AWS_ACCESS_KEY_ID"] = frozen.access_key
            options["AWS_SECRET_ACCESS_KEY"] = frozen.secret_key
            if frozen.token:
                options["AWS_SESSION_TOKEN"] = frozen.token
        return options


_CLIENTS: dict[tuple[int, Bucket], Any] = {}
_OPTIONS: dict[Bucket, tuple[float, dict[str, str]]] = {}
OPTIONS_TTL_S = 300.0  # resolved credentials are reused this long (temporary ones expire)


def _profile_region() -> str | None:
    try:
        import boto3
    except ImportError:
        return None
    region: str | None = boto3.session.Session().region_name
    return region


class BucketPath:
    """A key (or key prefix, a "folder") in an S3 bucket, walked like a `pathlib.Path`."""

    __slots__ = ("_folder", "_stat", "bucket", "key")

    def __init__(
        self, bucket: Bucket, key: str, stat: ObjectStat | None = None, *, folder: bool = False
    ) -> None:
        self.bucket = bucket
        self.key = "/".join(part for part in key.split("/") if part)
        self._stat = stat  # from the listing that found it
        self._folder = folder  # a common prefix of a listing

    # -- the pure path operations

    def __truediv__(self, other: str | PurePosixPath) -> BucketPath:
        return BucketPath(self.bucket, f"{self.key}/{other}")

    def __str__(self) -> str:
        return f"{S3_SCHEME}{self.bucket.name}/{self.key}".rstrip("/")

    def __repr__(self) -> str:
        return f"BucketPath({str(self)!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, BucketPath) and (other.bucket, other.key) == (
            self.bucket,
            self.key,
        )

    def __hash__(self) -> int:
        return hash((self.bucket, self.key))

    def __lt__(self, other: BucketPath) -> bool:
        return self.key < other.key

    @property
    def name(self) -> str:
        return self.key.rpartition("/")[2]

    @property
    def suffix(self) -> str:
        return PurePosixPath(self.name or "x").suffix

    @property
    def stem(self) -> str:
        return PurePosixPath(self.name or "x").stem if self.name else ""

    @property
    def parent(self) -> BucketPath:
        return BucketPath(self.bucket, self.key.rpartition("/")[0])

    def with_suffix(self, suffix: str) -> BucketPath:
        return self.parent / str(PurePosixPath(self.name).with_suffix(suffix))

    def with_name(self, name: str) -> BucketPath:
        return self.parent / name

    def is_relative_to(self, other: object) -> bool:
        if not isinstance(other, BucketPath) or other.bucket != self.bucket:
            return False
        return not other.key or self.key == other.key or self.key.startswith(other.key + "/")

    def relative_to(self, other: BucketPath) -> PurePosixPath:
        if not self.is_relative_to(other):
            raise ValueError(f"{self} is not under {other}")
        return PurePosixPath(self.key[len(other.key) :].lstrip("/") or ".")

    def absolute(self) -> BucketPath:
        return self

    def is_absolute(self) -> bool:
        return True

    # -- reading and writing

    def stat(self) -> ObjectStat:
        if self._stat is not None:
            return self._stat
        response = self._call("head_object", Key=self.key)
        return ObjectStat(
            int(response["ContentLength"]),
            _ns(response["LastModified"]),
            str(response.get("ETag", "")),
        )

    def exists(self) -> bool:
        return self.is_file() or self.is_dir()

    def is_file(self) -> bool:
        if not self.key or self._folder:
            return False
        try:
            self.stat()
        except FileNotFoundError:
            return False
        return True

    def is_dir(self) -> bool:
        if not self.key or self._folder:
            return True
        listing = self._call("list_objects_v2", Prefix=self.key + "/", MaxKeys=1)
        return bool(listing.get("KeyCount"))

    def iterdir(self) -> Iterator[BucketPath]:
        """The objects and "folders" (common prefixes) directly under this prefix."""
        prefix = self.key + "/" if self.key else ""
        for page in self._pages(Prefix=prefix, Delimiter="/"):
            for common in page.get("CommonPrefixes", []):
                yield BucketPath(self.bucket, common["Prefix"], folder=True)
            for item in page.get("Contents", []):
                if item["Key"] != prefix:
                    yield self._listed(item)

    def glob(self, pattern: str) -> Iterator[BucketPath]:
        """Entries directly under this prefix whose name matches `pattern` (no `/` in it)."""
        return (p for p in self.iterdir() if fnmatch.fnmatchcase(p.name, pattern))

    def rglob(self, pattern: str) -> Iterator[BucketPath]:
        """Every object anywhere under this prefix whose name matches `pattern`."""
        prefix = self.key + "/" if self.key else ""
        for page in self._pages(Prefix=prefix):
            for item in page.get("Contents", []):
                path = self._listed(item)
                if fnmatch.fnmatchcase(path.name, pattern):
                    yield path

    def read_bytes(self) -> bytes:
        body: bytes = self._call("get_object", Key=self.key)["Body"].read()
        return body

    def read_tagged(self) -> tuple[bytes, str]:
        """The object's bytes and its ETag, from one GET (FileNotFoundError when absent)."""
        response = self._call("get_object", Key=self.key)
        return response["Body"].read(), str(response["ETag"])

    def read_text(self, encoding: str = "utf-8") -> str:
        return self.read_bytes().decode(encoding)

    def open(self, mode: str = "rb") -> io.BufferedReader:
        """The object's bytes as a stream (read-only: objects are written whole)."""
        if mode != "rb":
            raise ValueError(f"{self}: S3 objects open for reading only ('rb'), not {mode!r}")
        body = self._call("get_object", Key=self.key)["Body"]
        return io.BufferedReader(_Stream(body), 1 << 20)

    def write_bytes(self, data: bytes) -> int:
        self._call("put_object", Key=self.key, Body=data)
        return len(data)

    def write_text(self, text: str, encoding: str = "utf-8") -> int:
        return self.write_bytes(text.encode(encoding))

    def put(self, body: Any, *, if_absent: bool = False, if_match: str | None = None) -> str | None:
        """PUT `body` (bytes or a binary file); the new ETag, or None when the condition
        (`if_absent`: no object there; `if_match`: the object still has that ETag) failed."""
        extra: dict[str, str] = {}
        if if_absent:
            extra["IfNoneMatch"] = "*"
        if if_match is not None:
            extra["IfMatch"] = if_match
        try:
            response = self._call("put_object", Key=self.key, Body=body, **extra)
        except _RefusedError:
            return None
        return str(response["ETag"])

    def unlink(self, missing_ok: bool = False, *, if_match: str | None = None) -> None:
        extra = {"IfMatch": if_match} if if_match is not None else {}
        with contextlib.suppress(_RefusedError):
            self._call("delete_object", Key=self.key, **extra)

    def mkdir(self, mode: int = 0o777, parents: bool = False, exist_ok: bool = False) -> None:
        """Nothing: S3 has no folders (a prefix exists while an object lies under it)."""

    def upload(self, local: Path, *, if_absent: bool = False) -> bool:
        """Upload a local file in one PUT; False when `if_absent` and the key was taken."""
        with local.open("rb") as handle:
            return self.put(handle, if_absent=if_absent) is not None

    def download(self, local: Path) -> None:
        self._call("download_file", Key=self.key, Filename=str(local))

    # -- internals

    def _listed(self, item: dict[str, Any]) -> BucketPath:
        stat = ObjectStat(int(item["Size"]), _ns(item["LastModified"]), str(item.get("ETag", "")))
        return BucketPath(self.bucket, item["Key"], stat)

    def _pages(self, **kwargs: Any) -> Iterator[dict[str, Any]]:
        token: str | None = None
        while True:
            extra = {"ContinuationToken": token} if token else {}
            page = self._call("list_objects_v2", **kwargs, **extra)
            yield page
            token = page.get("NextContinuationToken")
            if not page.get("IsTruncated") or not token:
                return

    def _call(self, operation: str, **kwargs: Any) -> Any:
        """One S3 request; a missing key is FileNotFoundError, a failed precondition
        `_RefusedError`, anything else a `StoreError` naming the key and the problem."""
        from botocore.exceptions import BotoCoreError, ClientError  # type: ignore[import-untyped]

        client = self.bucket.client()
        try:
            if operation == "download_file":
                return client.download_file(self.bucket.name, kwargs["Key"], kwargs["Filename"])
            return getattr(client, operation)(Bucket=self.bucket.name, **kwargs)
        except ClientError as exc:
            error = exc.response.get("Error", {})
            code = str(error.get("Code", ""))
            status = exc.response.get("ResponseMetadata", {}).get("HTTPStatusCode")
            if code in ("NoSuchKey", "404", "NotFound") and code != "NoSuchBucket":
                raise FileNotFoundError(str(self)) from exc
            if code in ("PreconditionFailed", "412", "ConditionalRequestConflict") or status in (
                409,
                412,
            ):
                raise _RefusedError(str(self)) from exc
            raise StoreError(_problem(self, code, error.get("Message"))) from exc
        except BotoCoreError as exc:
            raise StoreError(f"{self}: {exc}") from exc


class _RefusedError(Exception):
    """A conditional request whose condition did not hold."""


class _Stream(io.RawIOBase):
    """A botocore streaming body as a raw binary stream."""

    def __init__(self, body: Any) -> None:
        self._body = body

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        data = self._body.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        self._body.close()
        super().close()


def _ns(moment: Any) -> int:
    return int(moment.timestamp() * 1e9)


def _problem(path: BucketPath, code: str, message: Any) -> str:
    if code == "NoSuchBucket":
        return f"{path}: bucket {path.bucket.name!r} does not exist"
    if code in ("AccessDenied", "InvalidAccessKeyId", "SignatureDoesNotMatch", "403"):
        return (
            f"{path}: access refused ({code}: {message or 'forbidden'}); check the credentials "
            "(AWS_ACCESS_KEY_ID/AWS_SECRET_ACCESS_KEY or AWS_PROFILE)"
        )
    return f"{path}: S3 error {code}: {message or 'no message'}"


StorePath = Path | BucketPath


def store_location(uri: str | Path | BucketPath) -> StorePath:
    """The root a store URI names: a folder, or `s3://bucket[/prefix]` (no request made)."""
    if isinstance(uri, BucketPath | Path):
        return uri
    if not uri.startswith(S3_SCHEME):
        if "://" in uri or uri.lower().startswith("s3:"):  # s3:/x, S3://x: typos of a URI
            raise StoreError(f"{uri}: not a store location; give a folder or s3://bucket/prefix")
        return Path(uri)
    bucket, _, prefix = uri[len(S3_SCHEME) :].partition("/")
    if not bucket or not all(c.isalnum() or c in "-." for c in bucket):
        raise StoreError(f"{uri}: not an S3 store location; expected s3://bucket/prefix")
    return BucketPath(Bucket.from_env(bucket), prefix)


def is_remote(path: StorePath) -> bool:
    return isinstance(path, BucketPath)


def relative(path: StorePath, root: StorePath) -> str:
    """`path` relative to `root`, as a POSIX path."""
    if isinstance(path, BucketPath) and isinstance(root, BucketPath):
        return str(path.relative_to(root))
    if isinstance(path, Path) and isinstance(root, Path):
        return path.relative_to(root).as_posix()
    raise ValueError(f"{path} is not under {root}")


def confined(root: StorePath, name: object, *, top: tuple[str, ...] = ()) -> StorePath:
    """The path inside the store at `root` that `name`, a path read from one of the store's
    own files (a journal entry, a manifest), names. It must be what the store itself writes:
    a relative POSIX path of plain parts (no leading `/`, no `.`, `..` or empty part, no
    backslash or NUL), starting with one of `top` when given, and in a folder store lead
    through no symbolic link. Anything else is a `ValueError` naming the problem: a file
    planted in the store cannot make it reach outside."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"{name!r} is not a path")
    parts = name.split("/")
    if name.startswith("/") or any(p in ("", ".", "..") for p in parts):
        raise ValueError(f"{name!r} is not a relative path inside the store")
    if "\\" in name or "\0" in name or any(ord(c) < 32 for c in name):
        raise ValueError(f"{name!r} holds a character no store path has")
    if top and parts[0] not in top:
        raise ValueError(f"{name!r} is not under {' or '.join(t + '/' for t in top)}")
    path = root / name
    if isinstance(root, Path):
        walk = root
        for part in parts:
            walk = walk / part
            if walk.is_symlink():
                raise ValueError(f"{name!r} leads through a symbolic link ({walk})")
    return path


SMALL_LIMIT = 64 << 20  # the largest journal entry, mark, claim or manifest read whole


def read_small(path: StorePath, limit: int = SMALL_LIMIT) -> bytes:
    """The bytes of one of the store's own small files (a journal entry, a head mark, a
    claim, the taxonomy, a cache manifest), read only if it is a regular file: in a folder
    it is opened without following a symbolic link and without blocking, so a link to a
    FIFO, a device or /proc is refused (OSError) instead of hanging the reader; a file over
    `limit` bytes is a ValueError."""
    if isinstance(path, BucketPath):
        data = path.read_bytes()
    else:
        with open_regular(path) as f:
            data = f.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{path}: over {limit} bytes, larger than the store ever writes it")
    return data


def open_regular(path: Path) -> io.BufferedReader:
    """`path` opened for reading if it is a regular file: without following a symbolic link
    at its end and without blocking (a FIFO, a device, a link to /proc or /sys is an
    OSError, never a wait). For the store's own files (caches above all) that another
    process or person could have replaced."""
    flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    handle = os.open(path, flags)
    try:
        if not stat.S_ISREG(os.fstat(handle).st_mode):
            raise OSError(errno.EINVAL, "not a regular file", str(path))
        return os.fdopen(handle, "rb")
    except BaseException:
        os.close(handle)
        raise


def check_bucket(root: BucketPath) -> None:
    """Raise a `StoreError` naming the store when its bucket is missing, cannot be reached
    or refuses the credentials."""
    try:
        import boto3  # noqa: F401
    except ImportError as exc:
        raise StoreError(f"{root}: an S3 store needs boto3: pip install 'terrainlog[s3]'") from exc
    from botocore.exceptions import (
        BotoCoreError,
        ClientError,
        NoCredentialsError,
    )

    client = root.bucket.client()
    try:
        client.head_bucket(Bucket=root.bucket.name)
    except NoCredentialsError as exc:
        raise StoreError(
            f"{root}: no S3 credentials (set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or "
            "AWS_PROFILE)"
        ) from exc
    except ClientError as exc:
        code = str(exc.response.get("Error", {}).get("Code", ""))
        if code in ("404", "NoSuchBucket", "NotFound"):
            code = "NoSuchBucket"
        message = exc.response.get("Error", {}).get("Message")
        raise StoreError(_problem(root, code, message)) from exc
    except BotoCoreError as exc:
        where = root.bucket.endpoint or f"S3 in {root.bucket.region}"
        raise StoreError(f"{root}: cannot reach {where}: {exc}") from exc


def write_atomic(path: StorePath, data: bytes) -> None:
    """Write `data` so that `path` holds all of it or what it held before: in a folder a
    synced temporary file renamed over it, on S3 one PUT (atomic by itself)."""
    if isinstance(path, BucketPath):
        path.write_bytes(data)
        return
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def remove_tree(path: StorePath) -> None:
    """Remove a folder (or every object under a prefix) and what it holds."""
    if isinstance(path, BucketPath):
        for item in list(path.rglob("*")):
            item.unlink(missing_ok=True)
        return
    import shutil

    shutil.rmtree(path, ignore_errors=True)


def delta_location(path: StorePath) -> tuple[str, dict[str, str] | None]:
    """The URI and storage options deltalake opens the table at `path` with."""
    if isinstance(path, BucketPath):
        return str(path), path.bucket.storage_options()
    return str(path), None


class Lease:
    """A lock held through an S3 object, between processes on any machines.

    Taken by creating the object only if it is absent (If-None-Match: *); it holds its
    owner and an expiry `ttl_s` ahead, which a heartbeat thread pushes on while it is held
    (each renewal conditional on the ETag the holder wrote, If-Match). A holder that dies
    stops renewing: once the expiry has passed, a waiter takes the lease over with a write
    conditional on the dead holder's ETag, so that of several waiters exactly one wins.
    Released by a delete conditional on the holder's ETag. Expiries compare wall clocks:
    machines sharing a store must agree on the time to well within `ttl_s`.
    """

    def __init__(self, path: BucketPath, what: str, ttl_s: float | None = None) -> None:
        self.path = path
        self.what = what
        self.ttl_s = ttl_s or float(os.environ.get("TERRAINLOG_S3_LEASE_S") or LEASE_S)
        self.owner = uuid.uuid4().hex
        self.etag: str | None = None
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None

    def acquire(self, wait: float | None = None) -> bool:
        """Take the lease, waiting up to `wait` seconds (None: as long as it takes);
        whether it was taken."""
        deadline = None if wait is None else time.monotonic() + wait
        pause = 0.02
        while not self.try_acquire():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(pause)
            pause = min(0.5, pause * 1.5)
        return True

    def try_acquire(self) -> bool:
        """Take the lease if it is free or its holder's expiry has passed."""
        etag = self.path.put(self._body(), if_absent=True)
        if etag is None:
            current = self.holder()
            if current is None:
                return False  # released meanwhile: the next try may take it
            held, tag = current
            if float(held.get("expires", 0)) > time.time():
                return False
            etag = self.path.put(self._body(), if_match=tag)
            if etag is None:
                return False  # another waiter took it over first
        self.etag = etag
        self._stop.clear()
        self._beat = threading.Thread(target=self._renew, name=f"lease {self.path}", daemon=True)
        self._beat.start()
        return True

    def holder(self) -> tuple[dict[str, Any], str] | None:
        """What the lease object says (owner, expiry…) and its ETag; None when absent."""
        try:
            body, etag = self.path.read_tagged()
        except FileNotFoundError:
            return None
        try:
            data = json.loads(body)
        except ValueError:
            data = {}
        return (data if isinstance(data, dict) else {}), etag

    def release(self) -> None:
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
            self._beat = None
        if self.etag is not None:
            self.path.unlink(missing_ok=True, if_match=self.etag)
            self.etag = None

    def _body(self) -> bytes:
        return json.dumps(
            {
                "owner": self.owner,
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "what": self.what,
                "since": time.time(),
                "expires": time.time() + self.ttl_s,
            }
        ).encode()

    def _renew(self) -> None:
        while not self._stop.wait(self.ttl_s / 3):
            etag = self.etag
            if etag is None:
                return
            try:
                renewed = self.path.put(self._body(), if_match=etag)
            except StoreError:
                continue  # a failed request: the next beat tries again before the expiry
            if renewed is None:
                return  # taken over (this process was stalled past its expiry)
            self.etag = renewed
