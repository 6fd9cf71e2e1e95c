"""An ingest from the command line never imports pandas; pyarrow still converts pandas
objects as ever once anything imports it (ingest/startup.py). Each case runs in a fresh
interpreter: what pyarrow settles on lasts for its process."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
from pathlib import Path

from terrainlog.ingest.startup import YOUNG_THRESHOLD, fewer_collections
from tests.store_helpers import REPO


def _python(code: str, *argv: str) -> dict[str, object]:
    done = subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True,
        text=True,
        check=False,
        cwd=REPO,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


INGEST = """
import json, sys
from terrainlog.cli import main
code = main(["ingest", *sys.argv[1:], "--profile", "husky-borealtc", "--no-progress"])
during = "pandas" in sys.modules
unused = ("rosbags.typesys", "terrainlog.normalized.reader", "terrainlog.normalized.cache")
loaded = [m for m in unused if m in sys.modules]
import pyarrow as pa
import pandas as pd
categorical = pa.array(pd.Series(pd.Categorical(["a", "b", "a"])))
print(json.dumps({
    "code": code, "pandas_during_ingest": during, "loaded": loaded, "after": str(categorical.type)
}))
"""


def test_a_csv_ingest_imports_neither_pandas_nor_the_reader(
    tmp_path: Path, sample_dir: Path
) -> None:
    result = _python(INGEST, str(sample_dir / "ICE"), "--store", str(tmp_path / "store"))
    assert result == {
        "code": 0,
        "pandas_during_ingest": False,
        "loaded": [],  # nor rosbags' typestore, nor the normalised files' reader
        # imported afterwards, pandas objects convert as pandas objects (not as sequences)
        "after": "dictionary<values=large_string, indices=int8, ordered=0>",
    }


def test_a_csv_that_takes_the_slow_path_imports_pandas_and_lands(
    tmp_path: Path, sample_dir: Path
) -> None:
    """A file the pyarrow path hands to pandas (a column without a name) imports pandas
    during the ingest; the log lands, and pyarrow knows pandas objects afterwards."""
    run = tmp_path / "src" / "ICE"
    run.mkdir(parents=True)
    for src in sorted((sample_dir / "ICE").glob("*.csv")):
        text = src.read_text()
        if src.name.startswith("pro_"):  # an empty last column, its header unnamed
            text = "".join(line.rstrip("\n") + ",\n" for line in text.splitlines(True))
        (run / src.name).write_text(text)
    result = _python(INGEST, str(run), "--store", str(tmp_path / "store"))
    assert result["code"] == 0
    assert result["pandas_during_ingest"] is True
    assert result["after"] == "dictionary<values=large_string, indices=int8, ordered=0>"


SETTLE = """
import json, sys
from terrainlog.ingest.startup import settle_without_pandas
first = settle_without_pandas()
import pyarrow as pa
schema = pa.schema([("a", pa.string()), ("b", pa.float64())])
pa.Table.from_pylist([{"a": "x", "b": 1.5}], schema=schema)
quiet = "pandas" not in sys.modules
import pandas as pd
frame = pa.table({"a": [1, 2]}).to_pandas()
series = pa.array(pd.Series([1.5, None]))
print(json.dumps({
    "first": first, "again": settle_without_pandas(), "quiet": quiet,
    "frame": frame["a"].tolist(), "series_nulls": series.null_count,
    "categorical": str(pa.array(pd.Series(pd.Categorical(["x"]))).type),
    "loader_is_pandas_own": type(pd.__loader__).__name__,
}))
"""


def test_settling_without_pandas_then_importing_it() -> None:
    assert _python(SETTLE) == {
        "first": True,
        "again": False,  # pandas is there now: nothing to settle
        "quiet": True,  # a conversion with a schema asked nothing of pandas
        "frame": [1, 2],
        "series_nulls": 1,  # a pandas Series with a missing value: pandas' own conversion
        "categorical": "dictionary<values=large_string, indices=int8, ordered=0>",
        "loader_is_pandas_own": "SourceFileLoader",
    }


def test_fewer_collections_within_and_as_before_after() -> None:
    before = (gc.get_threshold(), gc.get_freeze_count())
    with fewer_collections():
        inside = (gc.get_threshold()[0], gc.get_freeze_count())
        made = [[n] for n in range(3)]  # made within: collected as ever
    assert inside[0] >= YOUNG_THRESHOLD
    assert inside[1] > 0  # what existed is frozen
    assert (gc.get_threshold(), gc.get_freeze_count()) == before
    assert gc.is_tracked(made)


AT_EXIT = """
import atexit, gc, json
from terrainlog.ingest.startup import no_collection_at_exit
atexit.register(lambda: print(json.dumps({"frozen_at_exit": gc.get_freeze_count() > 0,
                                          "added": added})))
before = atexit._ncallbacks()
no_collection_at_exit()
no_collection_at_exit()  # once per process
added = atexit._ncallbacks() - before
"""


def test_the_exit_freezes_everything_once() -> None:
    # atexit runs last-in first-out: the printer registered before runs after the freeze
    assert _python(AT_EXIT) == {"frozen_at_exit": True, "added": 1}
