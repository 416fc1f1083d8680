"""An elapsed-time line for long library calls that report no progress of their own.

IPOPT solves in ``ratetable profile`` take 5-20 s; the solver releases the
GIL, so a thread can refresh a tqdm line with the elapsed time meanwhile.
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["elapsed"]


@contextlib.contextmanager
def elapsed(desc: str, *, enabled: bool = True, interval: float = 0.25):
    """Show ``desc`` and the elapsed time on stderr (tqdm) while the body runs.

    Parameters
    ----------
    desc : str
        What is running.
    enabled : bool
        False: show nothing (not a terminal, or ``--no-progress``).
    interval : float
        Refresh period [s].
    """
    if not enabled:
        yield
        return
    from tqdm import tqdm

    bar = tqdm(total=None, desc=desc, bar_format="{desc}: {elapsed} elapsed", leave=False)
    stop = threading.Event()

    def tick() -> None:
        while not stop.wait(interval):
            bar.refresh()

    th = threading.Thread(target=tick, name="ratetable-progress", daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join()
        bar.close()
