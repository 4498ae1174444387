"""The FMUs' adapter runs as it is in the checkout (no build step edits it): the one adapter (slave_class of
fmu_runtime/guarded_slave.py) made from each component and instantiated here declares the variables, in the same
order, that its built FMU's modelDescription.xml lists. Reference: fmus/*.fmu, read with fmpy."""
import importlib

import pytest
from fmpy import read_model_description

from pendubot import FMU_DIR
from pendubot.build.fmus import FMU_SOURCES
from pendubot.src.fmu_runtime.guarded_slave import slave_class

pytestmark = pytest.mark.fast


@pytest.mark.parametrize("source", FMU_SOURCES, ids=lambda s: s.model)
def test_the_adapter_of_each_component_declares_the_fmus_variables(source, tmp_path):
    component = getattr(importlib.import_module(source.component_module), source.model)
    slave = slave_class(component)(instance_name="checkout", resources=str(tmp_path))
    declared = [v.name for v in slave.vars.values()]
    built = [v.name for v in read_model_description(str(FMU_DIR / f"{source.model}.fmu")).modelVariables]
    assert declared == built
