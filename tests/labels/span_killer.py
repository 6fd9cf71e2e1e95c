"""A process for the span kill test.

    python span_killer.py STORE LOG_ID before|after

labels a span of LOG_ID and SIGKILLs itself just before the span row's commit (the label
events have landed) or just after it (the journal is still there).
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any

from terrainlog.labels.spans import label_span
from terrainlog.store import Store, Table, tables


def main() -> None:
    root, log_id, when = sys.argv[1:4]
    append = tables.Table.append

    def killing(self: Table, *args: Any, **kwargs: Any) -> int:
        if self.path.name == "spans" and when == "before":
            os.kill(os.getpid(), signal.SIGKILL)
        version = append(self, *args, **kwargs)
        if self.path.name == "spans" and when == "after":
            os.kill(os.getpid(), signal.SIGKILL)
        return version

    tables.Table.append = killing  # type: ignore[method-assign]
    label_span(Store.open(root), log_id, 1.0, 8.0, "gravel", "ana")


if __name__ == "__main__":
    main()
