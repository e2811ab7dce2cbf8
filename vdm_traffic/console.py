"""Console helpers shared by the commands: SUMO's chatter off the terminal, a progress bar."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Callable, Iterator, TextIO


@contextlib.contextmanager
def sumo_messages_to_log_only() -> Iterator[TextIO]:
    """SUMO prints its warnings to the process's stderr as well as to sumo.log: keep the console
    for our progress and summary. Yields a stream on the real stderr."""
    sys.stderr.flush()
    saved = os.dup(2)
    console = os.fdopen(os.dup(saved), "w", buffering=1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        yield console
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        console.close()


def progress_bar(enabled: bool, stream: TextIO, label: str = "") -> tuple[Callable[[float, float], None] | None,
                                                                        Callable[[], None]]:
    """(update(done, total), close) of a percentage bar of simulated time; (None, no-op) when disabled."""
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=100.0, unit="%", bar_format="{l_bar}{bar}| {n:.0f}% sim [{elapsed}<{remaining}]",
               file=stream, disable=None, desc=label or None)

    def update(done: float, total: float) -> None:
        bar.n = min(100.0, 100.0 * done / total)
        bar.refresh()

    return update, bar.close
