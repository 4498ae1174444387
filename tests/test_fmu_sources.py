"""The FMU adapters import and run as they are in the checkout (no build step edits them): each one instantiated
here declares the variables, in the same order, that its built FMU's modelDescription.xml lists.
Reference: fmus/*.fmu, read with fmpy."""
import importlib

import pytest
from fmpy import read_model_description

from pendubot import FMU_DIR
from pendubot.build.fmus import FMU_SOURCES


@pytest.mark.parametrize("source", FMU_SOURCES, ids=lambda s: s.model)
def test_adapter_imports_as_it_is_and_declares_the_fmus_variables(source, tmp_path):
    component = getattr(importlib.import_module(source.component_module), source.model)
    runtime = importlib.import_module(source.component_module.rpartition(".")[0] + ".runtime")
    slave = runtime.slave_class(component)(instance_name="checkout", resources=str(tmp_path))
    declared = [v.name for v in slave.vars.values()]
    built = [v.name for v in read_model_description(str(FMU_DIR / f"{source.model}.fmu")).modelVariables]
    assert declared == built
