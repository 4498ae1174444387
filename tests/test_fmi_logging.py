"""Log messages reach the instance that sent them, with several instances alive and after others are freed
(fmpy's C logger proxy keeps one target per process; pendubot.fmi.logger dispatches by instance name)."""
import gc

import pytest
from pendubot.fmi.harness import FmuHarness

pytestmark = pytest.mark.fmu


def test_messages_go_to_their_own_instance(built_fmus):
    plant = FmuHarness(built_fmus["PendubotPlant"])
    lqr = FmuHarness(built_fmus["LqrGain"])
    other_plant = FmuHarness(built_fmus["PendubotPlant"])  # same default name: registered as PendubotPlant#2
    try:
        assert other_plant.instance_name != plant.instance_name
        for h in (plant, lqr, other_plant):
            h.initialize()
        plant.set(tau=float("nan"))
        assert plant.do_step(0.0, 0.01) == 3  # fmi2Error
        assert any("input tau = nan" in m for m in plant.errors())
        assert lqr.errors() == [] and other_plant.errors() == []
        lqr.close()
        gc.collect()
        other_plant.set(m1=-1.0)
        assert other_plant.do_step(0.0, 0.01) == 3  # logs after a freed instance: must not crash
        assert any("m1 = -1.0" in m for m in other_plant.errors())
        assert not any("m1" in m for m in plant.errors())
    finally:
        for h in (plant, lqr, other_plant):
            h.close()
