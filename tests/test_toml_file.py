"""Key positions in TOML files (pendubot.cosim.toml_file) and the shared file schema (pendubot.cosim.schema).
Reference: the TOML 1.0 grammar (tables, arrays of tables, inline tables, dotted and quoted keys); every expected
line below is read off the document in the test."""
import tomllib

import pytest

from pendubot import DATA_ROOT
from pendubot.cosim import schema
from pendubot.cosim.toml_file import TomlFile, key_lines, key_name

pytestmark = pytest.mark.fast

DOCUMENT = """\
# step_s in a comment comes first
title = "t"
connections = [
  "a.x -> b.u",   # the same text twice: each entry has its own line
  "a.x -> b.u",
]
[experiment]
stop_s = 1.0
step_s = 0.01   # step_s again
[[events]]
at_s = 0.1
[[events]]
at_s = 0.2
ad = 1
[events.sub]
k = 1
[axes]
"noise.seed" = [1, 2]
q.r = 3
[report]
plots = [
  { kind = "a", x = "y" },
  { kind = "b", x = "z" },
]
description = \"\"\"
at_s = 5 inside a string is not a key
\"\"\"
"""

EXPECTED = {("title",): 2, ("connections",): 3, ("connections", 0): 4, ("connections", 1): 5,
            ("experiment",): 7, ("experiment", "stop_s"): 8, ("experiment", "step_s"): 9,
            ("events", 0): 10, ("events", 0, "at_s"): 11, ("events", 1): 12, ("events", 1, "at_s"): 13,
            ("events", 1, "ad"): 14, ("events", 1, "sub"): 15, ("events", 1, "sub", "k"): 16,
            ("axes", "noise.seed"): 18, ("axes", "noise.seed", 1): 18, ("axes", "q", "r"): 19,
            ("report", "plots"): 21, ("report", "plots", 0, "x"): 22, ("report", "plots", 1): 23,
            ("report", "plots", 1, "x"): 23, ("report", "description"): 25}


def test_every_key_gets_the_line_it_is_written_on():
    tomllib.loads(DOCUMENT)   # the document is valid TOML
    lines = key_lines(DOCUMENT)
    assert {key: lines.get(key) for key in EXPECTED} == EXPECTED
    assert not any(len(key) >= 2 and key[-1] == "at_s" and line > 16 for key, line in lines.items())


def test_a_key_not_written_falls_back_to_its_table_then_to_the_file(tmp_path):
    file = TomlFile(tmp_path / "f.toml", DOCUMENT, tomllib.loads(DOCUMENT), ValueError)
    assert file.where(("experiment", "start_s")) == f"{tmp_path / 'f.toml'}, line 7"
    assert file.where(("nowhere",)) == str(tmp_path / "f.toml")
    assert str(file.error(("events", 1, "ad"), "boom")) == f"{tmp_path / 'f.toml'}, line 14: boom"


@pytest.mark.parametrize("path", sorted(p.relative_to(DATA_ROOT).as_posix()
                                        for p in (DATA_ROOT / "scenarios").rglob("*.toml")))
def test_shipped_files_every_key_on_its_line(path):
    text = (DATA_ROOT / path).read_text()
    rows = text.splitlines()
    for key, line in key_lines(text).items():
        last = key[-1]
        written = rows[line - 1]
        if isinstance(last, str):
            assert last in written, (key, line, written)
    schema.check(TomlFile(DATA_ROOT / path, text, tomllib.loads(text), ValueError),
                 schema.SWEEP if path.startswith("scenarios/sweeps/") else schema.SCENARIO)


def test_key_names_read_as_written():
    assert key_name(("events", 0, "at_s")) == "events[0].at_s"
    assert key_name(("components", "plant", "values", "q1_0")) == "components.plant.values.q1_0"


@pytest.mark.parametrize("text, message", [
    ("[experiment]\nstop_s = 1\nstpe_s = 0.01\n", r"line 3: experiment.stpe_s is unknown \(did you mean 'stop_s'\?\); allowed: mode, start_s"),
    ("[experiment]\nstop_s = 1\nstep_s = \"0.01\"\n", r"line 3: experiment.step_s = '0.01' must be a finite number"),
    ("[experiment]\nstop_s = 1\nstep_s = 0.0\n", r"line 3: experiment.step_s = 0.0 must be positive \(s\)"),
    ("[experiment]\nstop_s = 1\n", r"line 1: experiment.step_s is missing \(s\)"),
    ("[experiment]\nstop_s = 1\nstep_s = 0.01\n", r"s.toml: components is missing; give a \[components\] table"),
    ("[experiment]\nstop_s = 1\nstep_s = 0.01\nmode = \"gauss-seidel\"\n",
     r"line 4: experiment.mode = 'gauss-seidel' is not known; use one of 'sampled-data', 'jacobi'"),
    ("[experiment]\nstop_s = 1\nstep_s = 0.01\nconnections = []\n",
     r"line 4: experiment.connections is unknown.*must come before the first \[table\] header"),
    ("components = {}\n[experiment]\nstop_s = 1\nstep_s = 0.01\n[design]\nplant = { m1 = -0.1 }\n",
     r"line 6: design.plant.m1 = -0.1 must be positive"),
    ("components = {}\n[experiment]\nstop_s = 1\nstep_s = 0.01\n[[events]]\nat_s = 0.1\nvariable = \"p.u\"\n"
     "[[events]]\nvariable = \"p.u\"\nat_s = true\n",
     r"line 10: events\[1\].at_s = True must be a finite number \(s\)"),
])
def test_the_schema_names_key_line_and_what_to_give(tmp_path, text, message):
    file = TomlFile(tmp_path / "s.toml", text, tomllib.loads(text), ValueError)
    with pytest.raises(ValueError, match=message):
        schema.check(file, schema.SCENARIO)
