"""Reading a parsed YAML document: typed values that fail as one line naming the file and key."""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import InputError
from .model import Vec3


class Reader:
    """Typed access to a YAML mapping that reports errors with the file and key path."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, key: str, message: str):
        raise InputError(message, self.file, key)

    def mapping(self, value, key: str, allowed: tuple[str, ...]) -> dict:
        if value is None:
            return {}
        if not isinstance(value, dict):
            self.fail(key, f"expected a mapping, got {kind_of(value)}")
        for k in value:
            if not isinstance(k, str) or k not in allowed:
                close = close_matches(str(k), allowed, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                where = f"{key}.{k}" if key else str(k)
                self.fail(where, f"unknown key{hint}")
        return value

    def number(self, value, key, *, positive=False, nonneg=False, integer=False):
        if isinstance(value, str):
            # PyYAML follows YAML 1.1, which reads 1e6 and 1.0e6 as strings (it wants 1.0e+6)
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {kind_of(value)}")
        if not math.isfinite(value):
            self.fail(key, "must be finite")
        if integer:
            if float(value) != int(value):
                self.fail(key, "expected a whole number")
            value = int(value)
        if positive and value <= 0:
            self.fail(key, "must be positive")
        if nonneg and value < 0:
            self.fail(key, "must not be negative")
        return value if integer else float(value)

    def vec3(self, value, key, *, nonzero=False, nonneg=False) -> Vec3:
        if isinstance(value, bool) or not isinstance(value, (list, tuple)) or len(value) != 3:
            self.fail(key, "expected 3 numbers")
        out = tuple(self.number(v, f"{key}[{i}]", nonneg=nonneg) for i, v in enumerate(value))
        if nonzero and all(v == 0.0 for v in out):
            self.fail(key, "must not be zero")
        return out

    def color(self, value, key) -> Vec3:
        """An RGB triple, or one number for grey."""
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            v = self.number(value, key, nonneg=True)
            return (v, v, v)
        return self.vec3(value, key, nonneg=True)

    def boolean(self, value, key) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {kind_of(value)}")
        return value

    def choice(self, value, key, options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            self.fail(key, f"expected one of {', '.join(options)}, got {value!r}")
        return value

    def text(self, value, key) -> str:
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {kind_of(value)}")
        return value


def close_matches(word: str, options, n: int = 1) -> list[str]:
    """difflib's close matches (imported only for a message: it is not needed otherwise)."""
    import difflib

    return difflib.get_close_matches(word, options, n=n)


def kind_of(value) -> str:
    if value is None:
        return "nothing"
    return {bool: "a boolean", int: "a number", float: "a number", str: f"'{value}'",
            list: "a list", dict: "a mapping"}.get(type(value), type(value).__name__)


def read_yaml(path: str | Path):
    """The parsed YAML document of ``path`` (through documents.py's cache). Raises InputError
    naming the file (and the line of a syntax error) for a missing, unreadable or malformed
    file."""
    path = Path(path)
    try:
        data = path.read_bytes()
        # as read_text does it: UTF-8, universal newlines
        text = data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except FileNotFoundError:
        raise InputError("no such file", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", str(path)) from None
    from . import documents

    return documents.load(data, lambda: parse_yaml(text, path))


def parse_yaml(text: str, path: str | Path = "<yaml>"):
    """The document of YAML ``text`` (PyYAML's safe loader); InputError naming ``path`` and the
    line of a syntax error."""
    import yaml

    try:
        # libyaml's parser when PyYAML has it: 1 ms for the showcase, the pure-Python one 12-34
        # (the same SafeConstructor and resolver make the values)
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"malformed YAML: {problem}", str(path), where) from None
