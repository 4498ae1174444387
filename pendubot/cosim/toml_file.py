"""A TOML input file that knows where each key is written, so errors name the right line.

tomllib gives values but no positions. After tomllib has accepted the whole file, `key_lines` walks it once more,
statement by statement (a statement ends where tomllib accepts the lines read so far), and maps every key path to
its line: ("experiment", "step_s"), ("events", 1, "at_s"), ("connections", 3) for the fourth list entry.
"""
import re
import tomllib
from pathlib import Path

HEADER = re.compile(r"^\s*(\[\[?)(.*?)\]\]?\s*(#.*)?$")


class TomlFile:
    """path, text, data (from tomllib) and lines {key path: line number}; error() builds `error_class` messages
    that start with 'path, line N'."""

    def __init__(self, path, text, data, error_class, lines=None):
        """lines: {} for data that did not come from TOML text (then errors name the file only)."""
        self.path, self.text, self.data, self.error_class = Path(path), text, data, error_class
        if lines is None:
            try:
                lines = key_lines(text)
            except Exception:   # positions are a courtesy: a file tomllib accepted is never refused for them
                lines = {}
        self.lines = lines

    @classmethod
    def read(cls, path, error_class, hint):
        """The file at path; a missing file or a syntax error raises error_class naming the file (and hint)."""
        path = Path(path)
        if not path.is_file():
            raise error_class(f"file {path} not found; {hint}")
        text = path.read_text(encoding="utf-8")   # TOML files are UTF-8, whatever the locale
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise error_class(f"{path}: not valid TOML ({exc})") from None
        return cls(path, text, data, error_class)

    def line(self, key_path):
        """Line of key_path, else of its nearest enclosing key or table that is written in the file; None if none."""
        key_path = tuple(key_path)
        for n in range(len(key_path), 0, -1):
            if key_path[:n] in self.lines:
                return self.lines[key_path[:n]]
        return None

    def where(self, key_path):
        number = self.line(key_path)
        return f"{self.path}, line {number}" if number else str(self.path)

    def error(self, key_path, message):
        return self.error_class(f"{self.where(key_path)}: {message}")


def key_name(key_path):
    """('events', 0, 'at_s') -> 'events[0].at_s'."""
    out = ""
    for part in key_path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def key_lines(text):
    """{key path: 1-based line} for every table header, key and list entry of a valid TOML document."""
    lines = text.splitlines()
    found, table, arrays = {}, (), {}   # arrays: path of an array of tables -> number of its tables so far
    i = 0
    while i < len(lines):
        stripped = lines[i].strip()
        if not stripped or stripped.startswith("#"):
            i += 1
            continue
        header = HEADER.match(lines[i]) if stripped.startswith("[") else None
        if header:
            table = _resolve(_only_path(tomllib.loads(f"[{header.group(2)}]")), arrays)
            if header.group(1) == "[[":
                arrays[table] = arrays.get(table, 0) + 1
                table = table + (arrays[table] - 1,)
            found.setdefault(table, i + 1)
            i += 1
            continue
        end, statement = i, lines[i]
        while True:   # a statement ends where tomllib accepts it (multi-line arrays and strings)
            try:
                value = tomllib.loads(statement)
                break
            except tomllib.TOMLDecodeError:
                end += 1
                if end >= len(lines):
                    return found
                statement += "\n" + lines[end]
        _enter(found, table, value, lines, i, end)
        i = end + 1
    return found


def _only_path(data):
    path = ()
    while isinstance(data, dict) and len(data) == 1:
        key, data = next(iter(data.items()))
        path += (key,)
    return path


def _resolve(path, arrays):
    """A header path with the current index inserted after every array of tables it passes through."""
    out = ()
    for key in path:
        out += (key,)
        if out in arrays and out != path:
            out += (arrays[out] - 1,)
    return out


def _enter(found, prefix, value, lines, first, last):
    """Record the keys of one statement (lines first..last), nested inline tables and list entries included."""
    text = "\n".join(lines[first:last + 1])
    _walk(found, prefix, value, text, 0, lambda offset: first + text.count("\n", 0, offset) + 1)


def _walk(found, prefix, value, text, cursor, line_of):
    """Enter the keys or entries of value, searching text forward from cursor; returns the cursor after them."""
    if isinstance(value, dict):
        items = [(key, _key_pattern(key)) for key in value]
    elif isinstance(value, list):
        items = [(index, _entry_pattern(entry)) for index, entry in enumerate(value)]
    else:
        return cursor
    for key, pattern in items:
        match = pattern.search(text, cursor) if pattern else None
        at = match.start() if match else cursor
        found.setdefault(prefix + (key,), line_of(at))
        cursor = _walk(found, prefix + (key,), value[key], text, match.end() if match else cursor, line_of)
    return cursor


def _entry_pattern(entry):
    if isinstance(entry, str):
        return re.compile(re.escape(entry))
    return {dict: re.compile(r"\{"), list: re.compile(r"\[")}.get(type(entry))


def _key_pattern(key):
    bare = re.escape(key)
    return re.compile(rf"(?<![^\s{{,.]){bare}\s*[=.]|[\"']{bare}[\"']\s*[=.]")
