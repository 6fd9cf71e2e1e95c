"""What an ingest of CSV files loads: rosbags' bag readers only for a bag."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HEAVY = ("rosbags.highlevel", "rosbags.rosbag1", "rosbags.rosbag2", "terrainlog.ingest.readers.bag")

# The CLI in a fresh interpreter, then which of the heavy modules it had loaded.
CODE = """
import json, sys
from terrainlog.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "loaded": [m for m in HEAVY if m in sys.modules]}))
""".replace("HEAVY", repr(HEAVY))


def _ingest(tmp_path: Path, source: Path) -> dict[str, object]:
    argv = [str(source), "--profile", "husky-borealtc", "--store", str(tmp_path / "store")]
    done = subprocess.run(
        [sys.executable, "-c", CODE, "ingest", *argv, "--json", "--no-progress"],
        capture_output=True,
        text=True,
        check=False,
    )
    *summary, last = done.stdout.strip().splitlines()
    result: dict[str, object] = json.loads(last)
    result["outcomes"] = [(o["status"], o["error"]) for o in json.loads("\n".join(summary))]
    return result


def test_a_csv_ingest_leaves_the_bag_readers_unloaded(tmp_path: Path, sample_dir: Path) -> None:
    result = _ingest(tmp_path, sample_dir / "ICE")
    assert result == {"code": 0, "loaded": [], "outcomes": [("ingested", None)]}


def test_a_csv_ingest_loads_neither_pyarrow_compute_nor_multiprocessing(
    tmp_path: Path, sample_dir: Path
) -> None:
    """pyarrow.compute (25 ms of a start, imported by a cast or `fill_null` in passing) and
    multiprocessing (only for a pool of workers) stay out of a one-job CSV ingest."""
    argv = [str(sample_dir), "--profile", "husky-borealtc", "--store", str(tmp_path / "store")]
    code = CODE.replace(repr(HEAVY), repr(("pyarrow.compute", "multiprocessing")))
    done = subprocess.run(
        [sys.executable, "-c", code, "ingest", *argv, "--json", "--no-progress", "--jobs", "1"],
        capture_output=True,
        text=True,
        check=False,
    )
    *summary, last = done.stdout.strip().splitlines()
    assert json.loads(last) == {"code": 0, "loaded": []}
    assert {o["status"] for o in json.loads("\n".join(summary))} == {"ingested"}
