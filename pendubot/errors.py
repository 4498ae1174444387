"""The errors the package reports to a user, under one type, and the exit codes of the `pendubot` command.

Every mistake of input (a scenario, a sweep file, an archive, an FMU, a command-line value) and every fault of the
environment (a full disk, a file where a folder should be, a dead scheduler) reaches the user as a PendubotError
whose message is one line: what failed and what to change. The command prints it without a traceback and exits
with the error's `exit_code`. Anything else that escapes is a bug, and shows its traceback.

Exit codes of `pendubot` (docs/scenarios.md, "Outcomes and exit codes"):
    0    ran, and every run reached its goal (balanced; swung up and balanced)
    1    ran, and a run did not reach its goal (the pendulum fell) or failed (an FMU error, a timeout)
    2    a usage or input error, or a fault of the environment: nothing was run, or what was kept is named
    130  interrupted (Ctrl-C, SIGTERM): what was computed until then is kept
"""
import errno

EXIT_OK, EXIT_RUN_FAILED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class PendubotError(Exception):
    """A mistake of input or a fault of the environment; str() is one line naming what failed and the fix."""
    exit_code = EXIT_INPUT


class UsageError(PendubotError, ValueError):
    """A value given on the command line or to a Python function that cannot be used (names what to pass)."""


class UnknownName(UsageError, KeyError):
    """A name (a variable, a component) that is not there; the message lists what is."""

    def __str__(self):   # KeyError's own would quote the message
        return str(self.args[0]) if self.args else ""


class FmuError(PendubotError, RuntimeError):
    """An FMU refused a call or failed (the message names the FMU, the call and the FMU's own log text)."""
    exit_code = EXIT_RUN_FAILED


class EnvironmentFault(PendubotError, OSError):
    """The machine refused what the package needed (disk, permissions, memory, a process, a network peer)."""


# errno -> what to do about it, for the one-line message of an OSError
_FIXES = {
    errno.ENOSPC: "free space on that disk or write somewhere else",
    errno.EDQUOT: "free space within your quota or write somewhere else",
    errno.EACCES: "choose a place you may write to, or change its permissions",
    errno.EPERM: "choose a place you may write to, or change its permissions",
    errno.EROFS: "the file system is read-only; write somewhere else",
    errno.EEXIST: "a file is in the way; remove it or choose another path",
    errno.ENOTDIR: "a file is where a folder should be; remove it or choose another path",
    errno.EISDIR: "a folder is where a file should be; remove it or name a file",
    errno.ENOENT: "check the path",
    errno.ENAMETOOLONG: "choose a shorter path",
    errno.EMFILE: "too many open files; raise the limit (ulimit -n) or use fewer workers",
    errno.ENOMEM: "not enough memory; close other programs or make the run smaller",
    errno.ECONNREFUSED: "nothing listens there; start the server or check the address",
    errno.ETIMEDOUT: "the peer did not answer; check that it runs and the address is right",
}


def one_line(text):
    """text (an exception's message, a tool's output) with every run of whitespace, newlines too, as one space."""
    return " ".join(str(text).split())


def describe_os_error(exc, doing=""):
    """One line for an OSError: what was being done, on which path, the system's reason and what to change."""
    where = " ".join(f"'{p}'" for p in (exc.filename, exc.filename2) if p)
    reason = exc.strerror or str(exc) or type(exc).__name__
    fix = _FIXES.get(exc.errno, "")
    head = f"{doing}: " if doing else ""
    return f"{head}{where + ': ' if where else ''}{reason}" + (f" ({fix})" if fix else "")


def environment_fault(exc, doing=""):
    """An EnvironmentFault carrying exc's errno and the one-line message describe_os_error gives."""
    fault = EnvironmentFault(describe_os_error(exc, doing))
    fault.errno = exc.errno
    return fault
