"""The FmuHarness example in README.md runs as written (against the committed fmus/)."""
import re

import pytest
from pendubot import FMU_DIR, ROOT

pytestmark = pytest.mark.fmu


def test_readme_harness_example_runs(monkeypatch):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"    from pendubot.fmi.harness import FmuHarness\n(?:    .*\n)+", text).group(0)
    code = "\n".join(line[4:] for line in block.splitlines())
    monkeypatch.chdir(ROOT)
    assert (FMU_DIR / "LqrGain.fmu").is_file()
    exec(compile(code, "README.md", "exec"), {})
