"""The error types users see: bad input names the file and the key path of what is wrong."""


class InputError(Exception):
    """Bad input, reported as ``file: key.path: message`` on one line (the command exits 2).

    ``file`` is the scene (or mesh, or image, or jobs) file the problem is in; ``key`` is the
    path of the offending value inside it, e.g. ``lights[1].direction``. Either may be empty.
    """

    def __init__(self, message: str, file: str = "", key: str = ""):
        self.message = message
        self.file = str(file) if file else ""
        self.key = key
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.key, self.message) if p]
        return ": ".join(parts)


# The name of InputError before every bad-input error was one type; kept for callers.
SceneError = InputError


class OutputError(InputError):
    """An output that cannot be written (a temporary file, a rename, a full disk): one line
    naming the file, exit 2 like bad input, and no half-written file left behind. A subclass of
    InputError so that callers catching that still catch it; the message says it is the output."""


class ClusterError(InputError):
    """A Dask cluster that cannot be reached or started (``--scheduler``, ``--workers``): one
    line naming the address, exit 2. A subclass of InputError for callers catching that."""
