"""The one error type users see: it names the file and the key path of what is wrong."""


class SceneError(Exception):
    """Bad input, reported as ``file: key.path: message`` on one line.

    ``file`` is the scene (or mesh, or image) file the problem is in; ``key`` is the path of the
    offending value inside the scene, e.g. ``lights[1].direction``. Either may be empty.
    """

    def __init__(self, message: str, file: str = "", key: str = ""):
        self.message = message
        self.file = str(file) if file else ""
        self.key = key
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.key, self.message) if p]
        return ": ".join(parts)
