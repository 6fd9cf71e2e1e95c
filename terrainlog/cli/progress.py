"""Progress bars of the long commands: one helper, drawn on stderr only when it is a terminal.

Every long command takes `--no-progress` (`add_progress_arg`) and opens a `Progress` around
its work. The bar is drawn only when stderr is a terminal and --no-progress is not given, so
a log file or a pipe never receives carriage-return frames. The work reports how far it is
through the callback `Progress.step(done, total)`, the `on_step` parameter the jobs take
(`train`, `predict_segments`, `verify`, `create_dataset`, `segment_stored`, `retrain`);
`Progress.say(text)` prints a message line to stderr without breaking a drawn bar.
"""

from __future__ import annotations

import argparse
import sys
from types import TracebackType
from typing import Any

__all__ = ["Progress", "add_progress_arg", "draws_bars"]


def add_progress_arg(parser: argparse.ArgumentParser) -> None:
    """`--no-progress`, the option every long command takes."""
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (one is drawn on stderr only when stderr is a terminal)",
    )


def draws_bars(args: argparse.Namespace) -> bool:
    """Whether this command draws a bar: stderr is a terminal and --no-progress is absent."""
    if getattr(args, "no_progress", False):
        return False
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(isatty and isatty())


class Progress:
    """A bar of `unit`s on stderr (or nothing, where `draws_bars` says no).

    `step(done, total)` moves it (the total may change as the work learns it), `update(n)`
    adds to it, `say(text)` writes a line above it; `close` (or leaving the `with`) ends it.
    """

    def __init__(self, args: argparse.Namespace, unit: str, desc: str | None = None) -> None:
        self.enabled = draws_bars(args)
        self.unit = unit
        self.desc = desc
        self.bar: Any = None

    def _open(self, total: int | None) -> Any:
        if self.bar is None and self.enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit=self.unit, desc=self.desc, file=sys.stderr)
        return self.bar

    def start(self, total: int | None = None) -> Progress:
        """Draw the bar now (at 0 of `total`), before the first step."""
        self._open(total)
        return self

    def step(self, done: int, total: int) -> None:
        """`done` of `total` units are done."""
        bar = self._open(total)
        if bar is None:
            return
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    def update(self, n: int = 1) -> None:
        bar = self._open(None)
        if bar is not None:
            bar.update(n)

    def say(self, text: str) -> None:
        """A message line on stderr; above the bar where one is drawn."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
