"""Every command and code block of README.md and docs/*.md runs as written, so a stale example fails here.

What counts, in each document:
- every code block (indented by four spaces, or fenced): a Python block (fenced `python`, or starting with
  `from` / `import`) is saved as a script file in the workspace and run with `python script.py`; a shell block
  (fenced `sh`, or every line a command or a `#` comment) runs as written in bash, lines in order, stopping at the
  first failing one;
- every inline command: a code span starting with `.venv/bin/`, `.ci/`, `make`, `python` with a script or
  `-m`, or `VARIABLE=value `.
Each runs in a workspace: a copy of the checkout in a temporary folder (`.venv/bin/` there holds one wrapper per
program of the running interpreter's bin folder, and PYTHONPATH puts the copy's packages first), the examples of
all documents in document order, sharing it as a reader following the documents would. A run passes when it exits
with status 0 and prints no traceback. The same command written twice is run once.

Markers, an HTML comment directly before a block (on its own line) or a code span:
- `<!-- not run: why -->`: not run (an output sample, a sketch with placeholders, a command that needs the
  network or several machines, the test suite itself); a block that is neither runnable nor marked fails
  `test_every_block_and_command_is_run_or_marked`, as does a marker that precedes nothing;
- `<!-- slow: why -->`: runs in the `slow` tier (`-m "not slow"` leaves it out; `make test` runs it);
- `<!-- long: why -->`: also `slow`, and runs only with PENDUBOT_DOCS_LONG=1 (tiers of many minutes: the long
  fuzzing runs, the benchmarks that take minutes).
"""
import os
import re
import shutil
import stat
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from pendubot import ROOT

if os.environ.get("PENDUBOT_DOCS_EXAMPLE"):   # a documented command that runs the test suite: not this file again
    pytest.skip("inside a documented command run by tests/test_docs_examples.py", allow_module_level=True)

DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
MARKER = re.compile(r"<!--\s*(not run|slow|long)\s*:\s*(.*?)\s*-->", re.S)
# a command: a program of the environment or the checkout, make, python with a script or a module (not `python -`,
# the name of a way to run Python), or a variable set for a command
COMMAND = re.compile(r"^(\.venv/bin/\w|\.ci/|make(\s|$)|python3?\s+(-m\s|\S+\.py)|[A-Z][A-Z0-9_]*=\S*\s)")
FENCE = re.compile(r"^(\s*)```\s*([\w+-]*)\s*$")
REPO_FILE = re.compile(r"\b((?:tools|benchmarks|scenarios|tests|native|docs)/[\w./-]+\.\w+)")
IGNORED = {".git", ".pytest_cache", ".hypothesis", "__pycache__", ".ruff_cache", ".mypy_cache"}
IGNORED_AT_TOP = {"results", "cross-check", "build", "dist"}   # outputs; pendubot/build/ is source


@dataclass(frozen=True)
class Example:
    doc: str                 # the document, relative to the checkout
    line: int                # where it starts (1-based)
    kind: str                # "python", "shell" or "data"
    text: str
    mark: str = None         # None, "not run", "slow" or "long"
    reason: str = ""

    @property
    def id(self):
        return f"{self.doc}:{self.line}"


def _kind_of_block(lang, text):
    lines = [line for line in text.splitlines() if line.strip()]
    if lang in ("python", "py") or (not lang and lines and re.match(r"(from|import)\s", lines[0])):
        return "python"
    if lang in ("sh", "bash", "shell", "console") or (
            not lang and lines and all(COMMAND.match(l) or l.lstrip().startswith("#") for l in lines)):
        return "shell"
    return "data"


def parse(path, name=None):
    """(examples, problems) of one document: every code block and inline command with its marker; problems:
    markers that precede nothing they could mark. name: the document's name in ids (default: its path in the
    checkout)."""
    doc = name or str(path.relative_to(ROOT))
    lines = path.read_text().split("\n")
    prose = list(lines)          # the document with its code blocks (and the markers of blocks) blanked
    found, problems = [], []

    def block_marker(start):
        j = start - 1
        while j >= 0 and not lines[j].strip():
            j -= 1
        m = MARKER.fullmatch(lines[j].strip()) if j >= 0 else None
        if m:
            prose[j] = ""
            return m.group(1), m.group(2)
        return None, ""

    i = 0
    while i < len(lines):
        fence = FENCE.match(lines[i])
        if fence:
            indent, lang = len(fence.group(1)), fence.group(2)
            j = i + 1
            while j < len(lines) and not lines[j].strip().startswith("```"):
                j += 1
            text = "\n".join(line[indent:] for line in lines[i + 1:j])
            mark, reason = block_marker(i)
            found.append(Example(doc, i + 2, _kind_of_block(lang, text), text, mark, reason))
            for k in range(i, min(j + 1, len(lines))):
                prose[k] = ""
            i = j + 1
            continue
        if lines[i].startswith("    ") and lines[i].strip() and (i == 0 or not lines[i - 1].strip()):
            j = i
            while j < len(lines) and (lines[j].startswith("    ") or not lines[j].strip()):
                j += 1
            while not lines[j - 1].strip():
                j -= 1
            text = "\n".join(line[4:] for line in lines[i:j])
            mark, reason = block_marker(i)
            found.append(Example(doc, i + 1, _kind_of_block("", text), text, mark, reason))
            for k in range(i, j):
                prose[k] = ""
            i = j
            continue
        i += 1
    text = "\n".join(prose)
    spans = re.compile(r"(?:<!--\s*(not run|slow|long)\s*:\s*(.*?)\s*-->\s*)?`([^`\n]+)`", re.S)
    claimed = set()
    for m in spans.finditer(text):
        if m.group(1):
            claimed.add(m.start())
        if COMMAND.match(m.group(3)):
            line = text.count("\n", 0, m.start(3)) + 1
            found.append(Example(doc, line, "shell", m.group(3), m.group(1), (m.group(2) or "").strip()))
        elif m.group(1):
            problems.append(f"{doc}:{text.count(chr(10), 0, m.start()) + 1}: a marker before `{m.group(3)}`, "
                            "which is not a command")
    unquoted = re.sub(r"`[^`\n]+`", lambda q: " " * len(q.group(0)), text)   # a marker written as code is text
    for m in MARKER.finditer(unquoted):
        if m.start() not in claimed:
            problems.append(f"{doc}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r} precedes no block or "
                            "command")
    return sorted(found, key=lambda e: e.line), problems


def collect():
    """Every example of the documents, in document order, each command once (the first time it is written)."""
    examples, problems, seen = [], [], {}
    for path in DOCS:
        found, wrong = parse(path)
        problems += wrong
        for example in found:
            key = (example.kind, example.text.strip())
            if key in seen:
                first = seen[key]
                if example.mark and example.mark != first.mark:
                    problems.append(f"{example.id}: marked {example.mark!r}, but its first occurrence "
                                    f"{first.id} is marked {first.mark!r}")
                continue
            seen[key] = example
            examples.append(example)
    return examples, problems


EXAMPLES, PROBLEMS = collect()
RUNNABLE = [e for e in EXAMPLES if e.kind != "data" and e.mark != "not run"]


@pytest.mark.fast
def test_every_block_and_command_is_run_or_marked():
    assert PROBLEMS == []
    unmarked = [f"{e.id}: {e.text.splitlines()[0][:70]!r}" for e in EXAMPLES if e.kind == "data" and not e.mark]
    assert unmarked == [], ("blocks that are neither Python nor shell commands need <!-- not run: why --> before "
                            "them")
    assert [e.id for e in EXAMPLES if e.mark and not e.reason] == [], "every marker says why"
    missing = [(e.id, f) for e in EXAMPLES if e.mark == "not run" for f in REPO_FILE.findall(e.text)
               if not (ROOT / f).exists()]
    assert missing == [], "a command that is not run still names files of the checkout that exist"
    assert len(RUNNABLE) >= 15   # the parser finds the documents' examples (README alone has 10)


@pytest.mark.fast
def test_the_parser_sees_what_a_reader_sees(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("Run `.venv/bin/pendubot list` or <!-- not run: a placeholder --> `make test PY=X`.\n"  # 1
                   "\n"
                   "    .venv/bin/pendubot --version\n"                                                  # 3
                   "    # a comment\n"
                   "\n"
                   "<!-- slow: a long one -->\n"
                   "\n"
                   "```sh\n"
                   "make run\n"                                                                          # 9
                   "```\n"
                   "<!-- not run: a sketch -->\n"
                   "\n"
                   "    title = \"...\"\n"                                                              # 13
                   "\n"
                   "Prose, then `pendubot list` (a name, not a command), then Python:\n"
                   "\n"
                   "    from pendubot import ROOT\n"                                                      # 17
                   "\n"
                   "    print(ROOT)\n"
                   "\n"
                   "and a table:\n"
                   "\n"
                   "    a | b\n"                                                                          # 23
                   "\n"
                   "A marker quoted as code, `<!-- slow: why -->`, marks nothing.\n"
                   "<!-- not run: nothing follows -->\n"
                   "\n"
                   "some prose\n")
    found, problems = parse(doc, "doc.md")
    assert [(e.line, e.kind, e.mark) for e in found] == [
        (1, "shell", None), (1, "shell", "not run"), (3, "shell", None), (9, "shell", "slow"),
        (13, "data", "not run"), (17, "python", None), (23, "data", None)]
    assert found[1].reason == "a placeholder" and found[1].text == "make test PY=X"
    assert found[2].text == ".venv/bin/pendubot --version\n# a comment"
    assert found[5].text == "from pendubot import ROOT\n\nprint(ROOT)"
    assert len(problems) == 1 and "precedes no block" in problems[0]


def checkout_files():
    """The checkout's files: git's (committed or not ignored), else every file but environments, results and
    caches."""
    if (ROOT / ".git").exists() and shutil.which("git"):
        listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                                capture_output=True, text=True, check=True).stdout.splitlines()
        yield from (ROOT / name for name in listed if (ROOT / name).is_file())
        return
    for path in sorted(ROOT.rglob("*")):
        parts = path.relative_to(ROOT).parts
        if path.is_file() and not any(p in IGNORED or p.startswith(".venv") or p.endswith(".egg-info")
                                      for p in parts):
            yield path


# what citations of files outside the repository looked like (written split, so that this file does not match)
OUTSIDE = re.compile("|".join(["/wor" + "k/", r"\.\./shar" + "ed", "shared/pap" + "er", "paper/0" + "00_",
                               r"\bDESIG" + r"N\.md\b"]))


@pytest.mark.fast
def test_no_file_cites_a_file_outside_the_repository():
    cited = []
    for path in checkout_files():
        try:
            text = path.read_text()
        except (UnicodeDecodeError, OSError):   # binaries: FMUs, figures, the proxy
            continue
        cited += [f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}"
                  for m in OUTSIDE.finditer(text)]
    assert cited == [], "cite the paper by its title (README) and the design as docs/design.md"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A copy of the checkout with a .venv/bin/ of wrappers around the running interpreter's programs; returns
    (folder, environment)."""
    ws = tmp_path_factory.mktemp("docs") / "checkout"
    shutil.copytree(ROOT, ws, symlinks=True, ignore=lambda folder, names: [
        n for n in names if n in IGNORED or (n in IGNORED_AT_TOP and Path(folder) == ROOT)
        or n.startswith(".venv") or n.endswith(".egg-info")])
    real_bin = Path(sys.executable).parent
    shim = ws / ".venv" / "bin"
    shim.mkdir(parents=True)
    for program in sorted(real_bin.iterdir()):
        # not pip: nothing run from the documents may install into the running environment
        if program.is_file() and os.access(program, os.X_OK) and not program.name.startswith("pip"):
            wrapper = shim / program.name
            wrapper.write_text(f'#!/bin/sh\nexec "{program}" "$@"\n')
            wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    # not the make variables of a `make test` this runs under (CI's VENV=.venv-3.12 would name no venv here)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES")}
    env.update(PYTHONPATH=str(ws), PENDUBOT_DOCS_EXAMPLE="1", MPLBACKEND="Agg",
               PATH=os.pathsep.join([str(shim), os.environ.get("PATH", "")]))
    return ws, env


def _marks(example):
    if example.mark == "slow":   # a long command: its Python version is tested by the fast tests
        return [pytest.mark.slow, pytest.mark.once]
    if example.mark == "long":
        return [pytest.mark.slow, pytest.mark.once, pytest.mark.skipif(not os.environ.get("PENDUBOT_DOCS_LONG"),
                                                     reason=f"{example.reason}: set PENDUBOT_DOCS_LONG=1")]
    return [pytest.mark.fmu]   # a command or block of the documents: most run the FMUs


def run(example, ws, env):
    """Run one example in the workspace as written: (passed, what to say when not)."""
    if example.kind == "python":
        script = ws / f"doc_example_{Path(example.doc).stem}_{example.line}.py"
        script.write_text(example.text + "\n")
        argv = ["python", script.name]
    else:
        argv = ["bash", "-e", "-o", "pipefail", "-c", example.text]
    # the timeout only stops a hang (the longest examples take minutes); nothing is judged by time
    done = subprocess.run(argv, cwd=ws, env=env, capture_output=True, text=True, timeout=3600)
    output = done.stdout + done.stderr
    return (done.returncode == 0 and "Traceback (most recent call last)" not in output,
            f"{example.id} ({example.kind}) exited {done.returncode}:\n{example.text}\n--- output (end) ---\n"
            f"{output[-4000:]}")


@pytest.mark.parametrize("example", [pytest.param(e, id=e.id, marks=_marks(e)) for e in RUNNABLE])
def test_example_runs_as_written(example, workspace):
    passed, message = run(example, *workspace)
    assert passed, message


@pytest.mark.fmu
@pytest.mark.parametrize("kind, text", [
    ("shell", ".venv/bin/pendubot run scenarios/lqg.toml --stop 1"),                   # an option that is gone
    ("shell", ".venv/bin/pendubot list\n.venv/bin/pendubot run scenarios/lqg_old.toml"),  # a later line fails
    ("shell", "python tools/no_such_tool.py"),
    ("python", "from pendubot.run.runner import run_scenario, run_everything"),       # a name that is gone
    ("python", "import sys\nprint('Traceback (most recent call last):', file=sys.stderr)"),  # exit 0, a traceback
])
def test_a_stale_example_fails(kind, text, workspace):
    passed, message = run(Example("stale.md", 1, kind, text), *workspace)
    assert not passed and "stale.md:1" in message
