"""Put the C proxy in front of pythonfmu's Linux binary: the FMUs load in hosts without Python, and every fmi2 call
passes the proxy's FMI 2.0 guard (argument and state checks, resource URI parsing, status mapping, teardown).

pythonfmu's binaries/linux64/<model>.so calls the Python C API without linking libpython, so it loads only in a
process that already has Python (fmpy, libcosimpy). `install_proxy` rewrites a built FMU in place:

    binaries/linux64/<model>.so              -> native/*.c (PROXY_SOURCES), compiled (exports the same fmi2*)
    binaries/linux64/libpythonfmu-export.so  <- pythonfmu's library, byte for byte

On the first fmi2Instantiate the proxy finds the Python C API (already in the process, else a system
libpython3.13 ... 3.8, or the library named by PENDUBOT_LIBPYTHON), then loads pythonfmu's library beside it
and forwards every call. In a process without Python it starts the interpreter itself and never finalizes it.
native/README.md explains the search, the start and the shutdown order. `remove_proxy` undoes the change.

The proxy binary used by default is the committed native/linux64/pendubot_fmi2_proxy.so, so `pendubot build`
needs no compiler and gives the same bytes on every machine; `compile_proxy` rebuilds it from source.
The archive is rewritten with pendubot.build.archive's reproducible writer (sorted members, 1980-01-01 timestamps,
GUID from the contents), so applying the proxy twice, or on two machines, gives identical files.
"""
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from pendubot import SOURCE_ROOT
from pendubot.build.archive import serialize_description, set_content_guid, write_reproducible_zip
from pendubot.errors import PendubotError

NATIVE_DIR = SOURCE_ROOT / "native"   # the checkout's native/, or an installed package's copy (pendubot/src/native/)
PREBUILT_PROXY = NATIVE_DIR / "linux64" / "pendubot_fmi2_proxy.so"
PROXY_SOURCES = ("proxy.h", "proxy_python.c", "proxy_uri.c", "pendubot_fmi2_proxy.c")  # hash order, as in the Makefile
PLATFORM_DIR = "binaries/linux64"
REAL_LIBRARY = "libpythonfmu-export.so"       # pythonfmu's own file name and soname; the proxy loads this name
OVERRIDE_VARIABLE = "PENDUBOT_LIBPYTHON"      # optional: path or soname of the libpython to use
LIBPYTHON_CANDIDATES = tuple(f"libpython3.{minor}.so.1.0" for minor in range(13, 7, -1))  # as in proxy_python.c


class ProxyError(PendubotError, RuntimeError):
    """The FMU or the proxy binary is not what install_proxy expects; the message says what to change."""


def compile_proxy(out_dir, cc="gcc"):
    """Compile the proxy (and the C test and fuzz hosts) into out_dir; return the proxy's path."""
    out_dir = Path(out_dir).resolve()
    result = subprocess.run(["make", "-s", "-C", str(NATIVE_DIR), f"OUT={out_dir}", f"CC={cc}"],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise ProxyError(f"compiling the FMU proxy failed (make -C {NATIVE_DIR}):\n{result.stderr}")
    return out_dir / PREBUILT_PROXY.name


def wrap_binaries(members, model_identifier, proxy=PREBUILT_PROXY):
    """In an FMU's members (name -> bytes): pythonfmu's linux64 library moves to libpythonfmu-export.so and the
    proxy takes its place. Idempotent: on members that already carry a proxy only the proxy is replaced."""
    proxy = Path(proxy)
    if not proxy.is_file():
        raise ProxyError(f"no proxy binary at {proxy}; run `make -C {NATIVE_DIR}` to build it")
    proxy_bytes = proxy.read_bytes()
    if b"fmi2Instantiate" not in proxy_bytes or b"PyGILState_Ensure" not in proxy_bytes:
        raise ProxyError(f"{proxy} is not the pendubot FMU proxy (built from {NATIVE_DIR})")
    binary, real = f"{PLATFORM_DIR}/{model_identifier}.so", f"{PLATFORM_DIR}/{REAL_LIBRARY}"
    if binary not in members:
        raise ProxyError(f"the FMU has no {binary}; build it with pythonfmu first")
    if real not in members:
        if b"PyGILState_Ensure" not in members[binary] or b"fmi2Instantiate" not in members[binary]:
            raise ProxyError(f"{binary} is not a pythonfmu binary; refusing to wrap it")
        members[real] = members[binary]
    members[binary] = proxy_bytes


def install_proxy(fmu_path, proxy=PREBUILT_PROXY):
    """Rewrite an already built pythonfmu FMU in place so that it carries the proxy; return its path."""
    fmu_path, members, root = _read(fmu_path)
    wrap_binaries(members, root.find("CoSimulation").get("modelIdentifier"), proxy)
    _write(fmu_path, members, root)
    return fmu_path


def remove_proxy(fmu_path):
    """Undo install_proxy in place: pythonfmu's library becomes binaries/linux64/<model>.so again."""
    fmu_path, members, root = _read(fmu_path)
    real = f"{PLATFORM_DIR}/{REAL_LIBRARY}"
    if real in members:
        members[f"{PLATFORM_DIR}/{root.find('CoSimulation').get('modelIdentifier')}.so"] = members.pop(real)
        _write(fmu_path, members, root)
    return fmu_path


def _read(fmu_path):
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as archive:
        members = {info.filename: archive.read(info.filename) for info in archive.infolist() if not info.is_dir()}
    if "modelDescription.xml" not in members:
        raise ProxyError(f"{fmu_path} is not an FMU: it has no modelDescription.xml")
    root = ET.fromstring(members["modelDescription.xml"])
    if root.find("CoSimulation") is None:
        raise ProxyError(f"{fmu_path} has no CoSimulation element; the proxy wraps pythonfmu co-simulation FMUs")
    return fmu_path, members, root


def _write(fmu_path, members, root):
    """Write with pendubot.build.archive's reproducible writer; the GUID follows the new contents."""
    set_content_guid(root, members)
    members["modelDescription.xml"] = serialize_description(root)
    write_reproducible_zip(fmu_path, members)
