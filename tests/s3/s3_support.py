"""Helpers of the S3 store tests: copying a store between buckets on the loopback server."""

from __future__ import annotations

from terrainlog.store.files import BucketPath, store_location

__all__ = ["copy_prefix"]


def copy_prefix(source: str, target: str) -> None:
    """Copy every object of s3://bucket/prefix `source` to `target` (server side)."""
    src, dst = store_location(source), store_location(target)
    assert isinstance(src, BucketPath) and isinstance(dst, BucketPath)
    client = src.bucket.client()
    for item in src.rglob("*"):
        client.copy_object(
            Bucket=dst.bucket.name,
            Key=f"{dst.key}/{item.relative_to(src)}",
            CopySource={"Bucket": src.bucket.name, "Key": item.key},
        )
