"""One function on a second thread while this one works (NumPy's and OpenImageIO's loops
release the GIL, so on 2 cores the two run at once). A plain thread: concurrent.futures would
add 5 ms to a command's start-up."""

from __future__ import annotations

import threading


class Background:
    """``fn(*args)`` started on a thread; ``result()`` waits and returns it, or raises what it
    raised."""

    def __init__(self, fn, *args):
        self._value = self._error = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True)
        self._thread.start()

    def _run(self, fn, args):
        try:
            self._value = fn(*args)
        except BaseException as exc:        # handed to result()'s caller
            self._error = exc

    def join(self) -> None:
        """Wait for it, whatever it gives."""
        self._thread.join()

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value
