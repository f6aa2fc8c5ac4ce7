"""The one progress bar of the commands: frames done, rate and ETA on stderr (tqdm)."""

from __future__ import annotations

import sys


def progress_bar(total: int, desc: str, enabled: bool, done: int = 0):
    """A tqdm bar of ``total`` frames, ``done`` of them already there, labelled ``desc``; a
    silent stand-in with the same ``update(n)`` and ``close()`` when not ``enabled``."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="frame", desc=desc, file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass
