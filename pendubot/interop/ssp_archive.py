"""An .ssp archive opened for reading, with every member checked before anything is read or written.

    with SspArchive("lqg.ssp") as archive:
        ssd_bytes = archive.read("SystemStructure.ssd")      # the exact bytes that are then validated and parsed
        name = archive.resolve("resources/LqrGain.fmu", "component lqr: source")   # a member's name, or refused
        archive.extract(name, folder)                          # streamed, within the size limits

Rules (checked from the zip's central directory when the archive is opened; each break raises ArchiveError, a
ScenarioError, naming the archive, the member and what to change):
- a member's name is a relative path with '/' separators: no absolute path, no drive letter, no backslash, no
  '..' part; two names that are the same path after normalisation ('./X' and 'X', 'a//b' and 'a/b') are refused;
- no symbolic links;
- limits (ArchiveLimits): the uncompressed sizes add up to at most `total_bytes` (default 1 GiB), and a member of
  at least `ratio_from_bytes` (1 MiB) expands at most `ratio` (200) times its compressed size (an FMU in our
  exports: 1, an FMU's members 2-4, our SSD 12; a zero-filled file: about 1000). Extraction counts the bytes it writes against the same limits and the
  member's declared size, so a central directory that understates a size cannot get more written.
Paths the SSD names (component sources, parameter binding sources) are URI references relative to the SSD at
the root; `resolve` percent-decodes them and applies the same rules, and the result must be a member.
"""
import posixpath
import stat
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlsplit

from pendubot.cosim.scenario import ScenarioError

CHUNK = 1 << 20


class ArchiveError(ScenarioError):
    """An .ssp archive breaks a rule of SspArchive (a path, a link, a limit) or is damaged."""


@dataclass(frozen=True)
class ArchiveLimits:
    total_bytes: int = 1 << 30        # all members, uncompressed
    ratio: float = 200.0              # uncompressed / compressed size of one member ...
    ratio_from_bytes: int = 1 << 20   # ... of at least this many bytes uncompressed


def member_path(name):
    """The normalised relative path of an archive path, or (None, the rule it breaks)."""
    if "\\" in name:
        return None, "uses a backslash; zip paths use '/'"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return None, "is an absolute path; give a path relative to the archive's root"
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if ".." in parts:
        return None, "contains '..'; every path must stay inside the archive"
    if not parts:
        return None, "names the archive's root, not a file"
    return posixpath.join(*parts), None


class SspArchive:
    def __init__(self, ssp_file, limits=None):
        self.path, self.limits, self.written = Path(ssp_file), limits or ArchiveLimits(), 0
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise ArchiveError(f"{self.path}: not a readable .ssp (zip) archive: {exc}") from None
        try:
            self.members = self._checked_members()
        except BaseException:
            self.zip.close()
            raise

    def _checked_members(self):
        """{normalised name: ZipInfo} of the file members (folders are kept out), after every rule above."""
        members, total, limits = {}, 0, self.limits
        for info in self.zip.infolist():
            name, problem = member_path(info.filename)
            if problem:
                raise self.error(info.filename, problem)
            if name in members or name + "/" in members:
                raise self.error(info.filename, f"is the same path as another member after normalisation "
                                                f"({name!r}); remove one of them")
            if info.create_system == 3 and stat.S_ISLNK(info.external_attr >> 16):
                raise self.error(info.filename, "is a symbolic link; store the file itself")
            total += info.file_size
            if total > limits.total_bytes:
                raise self.error(info.filename, f"brings the uncompressed size to {total:,} bytes, over the limit "
                                                f"of {limits.total_bytes:,} (ArchiveLimits.total_bytes)")
            ratio = info.file_size / max(info.compress_size, 1)
            if info.file_size >= limits.ratio_from_bytes and ratio > limits.ratio:
                raise self.error(info.filename, f"expands {ratio:.0f} times ({info.compress_size:,} -> "
                                                f"{info.file_size:,} bytes), over the limit of {limits.ratio:g} "
                                                "(ArchiveLimits.ratio); a file this compressible is not an FMU or "
                                                "an SSP document")
            members[name + "/" if info.is_dir() else name] = info
        return {name: info for name, info in members.items() if not name.endswith("/")}

    def error(self, member, problem):
        return ArchiveError(f"{self.path}: member {member!r} {problem}")

    def resolve(self, reference, what):
        """The member a path in the SSD names (relative to the SSD at the root), or ArchiveError saying why not."""
        parts = urlsplit(reference)
        if parts.scheme or parts.netloc:
            raise ArchiveError(f"{self.path}: {what} {reference!r} is a URI with a scheme; give a path inside the "
                               "archive (such as resources/X.fmu)")
        name, problem = member_path(unquote(parts.path))
        if problem:
            raise ArchiveError(f"{self.path}: {what} {reference!r} {problem}")
        if name not in self.members:
            files = sorted(self.members)
            raise ArchiveError(f"{self.path}: {what} {reference!r} is not a file in the archive; give the path of "
                               f"one of its files, relative to its root: {files[:6]}{' ...' if files[6:] else ''}")
        return name

    def read(self, name):
        """A member's bytes (within the limits)."""
        return b"".join(self._chunks(name))

    def extract(self, name, folder):
        """Write a member under folder at its normalised path; return the file's Path."""
        target = Path(folder, *name.split("/"))
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(target, "wb") as out:
            for chunk in self._chunks(name):
                out.write(chunk)
        return target

    def _chunks(self, name):
        info, written = self.members[name], 0
        try:
            with self.zip.open(info) as stream:
                while chunk := stream.read(CHUNK):
                    written += len(chunk)
                    self.written += len(chunk)
                    if written > info.file_size:
                        raise self.error(info.filename, f"decompresses to more than its declared "
                                                        f"{info.file_size:,} bytes; the archive is damaged")
                    if self.written > self.limits.total_bytes:
                        raise self.error(info.filename, f"brings what was read over the limit of "
                                                        f"{self.limits.total_bytes:,} bytes "
                                                        "(ArchiveLimits.total_bytes)")
                    yield chunk
        except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError,
                OSError) as exc:   # a corrupt stream (zlib, bz2, lzma), a bad CRC, an unsupported method
            raise self.error(info.filename, f"cannot be read ({exc}); the archive is damaged, write it "
                                            "again") from None

    def close(self):
        self.zip.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
