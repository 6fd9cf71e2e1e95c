"""The whole shared BorealTC set: all 72 runs register and read back."""

from __future__ import annotations

from pathlib import Path

from conftest import check_patches, ingest_cli, read_store_logs
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from terrainlog.channels import SAMPLE_BLOCK_TYPE
from terrainlog.store import Store

WHEELS_ONLY = {"FLOORING/04", "FLOORING/06", "ICE/01", "MIXED/00"}


def test_all_72_runs_register_and_read_back(tmp_path: Path, shared_borealtc: Path) -> None:
    root = tmp_path / "store"
    from terrainlog.cli import main

    assert (
        main(
            [
                "ingest",
                str(shared_borealtc),
                "--profile",
                "husky-borealtc",
                "--store",
                str(root),
                "--jobs",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    rows = read_store_logs(root)
    assert len(rows) == 72
    wheels_only = {r["name"] for r in rows if r["channels"][0] == "wheels"}
    assert wheels_only == WHEELS_ONLY
    for r in rows:
        if r["name"] in WHEELS_ONLY:
            assert any("no imu file" in w for w in r["warnings"])
        else:
            assert r["channels"] == ["imu", "wheels", "travel"] and not r["warnings"]
    terrains = {r["terrain"] for r in rows}
    assert terrains == {"asphalt", "flooring", "ice", "sandy_loam", "snow", None}

    store = Store.open(root)
    segments = 0
    for r in rows:
        with store.objects.path_of(r["object_sha256"]).open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            typestore = get_typestore(Stores.EMPTY)
            summary = reader.get_summary()
            assert summary is not None
            for schema in summary.schemas.values():  # decode from the schemas in the file
                typestore.register(get_types_from_msg(schema.data.decode(), schema.name))
            for schema, _c, message in reader.iter_messages():
                assert schema is not None
                msg = typestore.deserialize_cdr(message.data, schema.name)
                if schema.name == SAMPLE_BLOCK_TYPE:
                    assert msg.sample_count > 0
                else:
                    segments += 1
    assert segments > 0
    assert check_patches(root) == 72  # every patch of every run spans 0.3 m
    # Ingesting again changes nothing.
    assert (
        ingest_cli(str(shared_borealtc), "--profile", "husky-borealtc", "--store", str(root)) == 0
    )
    assert len(read_store_logs(root)) == 72
