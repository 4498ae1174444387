"""Block diagrams (the paper's Figure 5) drawn from a scenario's own wiring: pendubot.run.diagram and
`pendubot diagram`. Every shipped scenario draws; the boxes, their order and the arrows are the scenario's and the
master's plan, so a connection added to a file shows as an arrow and an algebraic loop is refused as the master
refuses it."""
import pytest
from fmpy import read_model_description

from pendubot import FMU_DIR, SCENARIO_DIR
from pendubot.cli import main
from pendubot.cosim.master import Master
from pendubot.cosim.scenario import ScenarioError, load_scenario
from pendubot.run.diagram import block_diagram, block_layout

SHIPPED = sorted(SCENARIO_DIR.glob("*.toml"))
PNG = b"\x89PNG\r\n\x1a\n"


def local_copy(tmp_path, name, edit=lambda text: text):
    """A shipped scenario copied to tmp_path with its FMU paths made absolute, after edit(text)."""
    text = (SCENARIO_DIR / name).read_text().replace('"../fmus/', f'"{FMU_DIR.as_posix()}/')
    path = tmp_path / name
    path.write_text(edit(text))
    return path


@pytest.mark.fast
@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_draws_its_own_wiring(path, tmp_path):
    scenario = load_scenario(path)
    layout = block_layout(scenario)
    order = [inst.name for inst in Master(scenario, warn=lambda m: None).order]
    assert [box.name for box in layout.boxes] == order            # left to right in evaluation order
    assert [box.order for box in layout.boxes] == list(range(1, len(order) + 1))
    assert all(a.right < b.x for a, b in zip(layout.boxes, layout.boxes[1:]))
    for box in layout.boxes:
        component = scenario.components[box.name]
        assert box.model == read_model_description(str(component.fmu)).modelName
        assert box.fmu == component.fmu.name
    wired = {}
    for c in scenario.connections:
        wired.setdefault((c.source[0], c.target[0]), []).append((c.source[1], c.target[1]))
    assert {(a.source, a.target): list(a.pairs) for a in layout.arrows} == wired
    for arrow in layout.arrows:   # feedback: the source is not earlier in the order; routed below the boxes
        assert arrow.feedback == (order.index(arrow.source) >= order.index(arrow.target))
        assert (arrow.route == "below") == arrow.feedback
        assert all(a.y > y or a.top < y or not (a.x < x < a.right)  # no route crosses a box
                   for (x, y) in arrow.points[1:-1] for a in layout.boxes)
    out = block_diagram(path, tmp_path / "diagram.png")
    assert out.read_bytes()[:8] == PNG


@pytest.mark.fast
def test_the_lqg_diagram_is_the_papers_loop():
    layout = block_layout(SCENARIO_DIR / "lqg.toml")
    assert [(b.name, b.model) for b in layout.boxes] == [
        ("plant", "PendubotPlant"), ("noise", "NoiseSource"), ("kalman", "KalmanEstimator"), ("lqr", "LqrGain")]
    plant, noise, kalman, lqr = layout.boxes
    assert plant.feedthrough == ((("q1", "q2"), ()),) and plant.held == ("tau",)   # no feedthrough: tau is held
    assert noise.feedthrough == ((("y1",), ("u1",)), (("y2",), ("u2",)))
    assert kalman.feedthrough == ((("q1", "q2", "qd1", "qd2"), ("y1", "y2")),) and kalman.held == ("u",)
    assert lqr.feedthrough == ((("tau",), ("q1", "q2", "qd1", "qd2")),) and lqr.held == ()
    assert layout.arrow("plant", "noise").pairs == (("q1", "u1"), ("q2", "u2"))
    assert layout.arrow("plant", "noise").route == "straight"
    for target in ("plant", "kalman"):
        tau = layout.arrow("lqr", target)
        assert tau.feedback and tau.held and tau.route == "below"
    assert layout.arrow("lqr", "plant").lane != layout.arrow("lqr", "kalman").lane   # overlapping spans


@pytest.mark.fast
def test_a_connection_added_to_a_scenario_shows_as_an_arrow(tmp_path):
    before = block_layout(local_copy(tmp_path, "lqg.toml"))
    assert ("plant", "lqr") not in {(a.source, a.target) for a in before.arrows}
    after = block_layout(local_copy(tmp_path, "lqg.toml", lambda text: text.replace(
        '"lqr.tau -> kalman.u",', '"lqr.tau -> kalman.u",\n  "plant.qd1 -> noise.u3",').replace("u3 = 0.0, ", "")))
    assert after.arrow("plant", "noise").pairs == (("q1", "u1"), ("q2", "u2"), ("qd1", "u3"))
    assert after.box("noise").feedthrough == ((("y1",), ("u1",)), (("y2",), ("u2",)))   # y3 is not connected
    assert [b.name for b in after.boxes] == [b.name for b in before.boxes]


@pytest.mark.fast
def test_a_connection_removed_from_a_scenario_loses_its_arrow(tmp_path):
    layout = block_layout(local_copy(tmp_path, "lqg.toml", lambda text: text.replace('  "lqr.tau -> kalman.u",\n',
                                                                                     "")))
    assert ("lqr", "kalman") not in {(a.source, a.target) for a in layout.arrows}
    assert layout.box("kalman").held == ()
    assert layout.arrow("lqr", "plant").lane == 0


@pytest.mark.fast
def test_an_arrow_over_boxes_is_routed_above_them():
    layout = block_layout(SCENARIO_DIR / "swing_up_lqr.toml")
    assert [b.name for b in layout.boxes] == ["plant", "lqr", "swing_up", "supervisor"]
    assert layout.arrow("plant", "lqr").route == "straight"
    above = [layout.arrow("plant", "swing_up"), layout.arrow("plant", "supervisor"), layout.arrow("lqr", "supervisor")]
    assert {a.route for a in above} == {"above"}
    top = max(b.top for b in layout.boxes)
    assert all(min(y for _, y in a.points[1:-1]) > top for a in above)
    lanes = {(a.source, a.target): a.lane for a in above}
    assert lanes[("plant", "supervisor")] != lanes[("plant", "swing_up")]   # their spans overlap
    assert lanes[("plant", "supervisor")] != lanes[("lqr", "supervisor")]


def algebraic_loop(tmp_path):
    """lqr_noisy.toml with the torque, not q1, fed into the noise source: noise.y1 -> lqr.q1 and lqr.tau ->
    noise.u1 are both direct feedthrough."""
    return local_copy(tmp_path, "lqr_noisy.toml", lambda text: text.replace('"plant.q1 -> noise.u1"',
                                                                            '"lqr.tau -> noise.u1"'))


@pytest.mark.fast
def test_an_algebraic_loop_is_refused_with_the_masters_error(tmp_path, capsys):
    path = algebraic_loop(tmp_path)
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError) as master_error:
        Master(scenario, warn=lambda m: None)
    assert "algebraic loop" in str(master_error.value)
    with pytest.raises(ScenarioError) as diagram_error:
        block_layout(scenario)
    assert str(diagram_error.value) == str(master_error.value)
    assert main(["diagram", str(path), "-o", str(tmp_path / "loop.png")]) == 2
    err = capsys.readouterr().err
    assert "algebraic loop" in err and "Traceback" not in err
    assert not (tmp_path / "loop.png").exists()


@pytest.mark.fast
def test_the_command_writes_the_png(tmp_path, capsys, monkeypatch):
    out = tmp_path / "lqg.png"
    assert main(["diagram", str(SCENARIO_DIR / "lqg.toml"), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG and f"wrote {out}" in capsys.readouterr().out
    monkeypatch.chdir(tmp_path)   # the default name, in the current folder
    assert main(["diagram", str(SCENARIO_DIR / "lqr_nominal.toml"), "--mode", "jacobi"]) == 0
    assert (tmp_path / "lqr_nominal_block_diagram.png").read_bytes()[:8] == PNG


@pytest.mark.fast
def test_jacobi_mode_keeps_the_plan(tmp_path):
    from dataclasses import replace
    scenario = load_scenario(SCENARIO_DIR / "lqg.toml")
    sampled, jacobi = block_layout(scenario), block_layout(replace(scenario, mode="jacobi"))
    assert jacobi.mode == "jacobi" and jacobi.boxes == sampled.boxes and jacobi.arrows == sampled.arrows


@pytest.mark.fmu
def test_paper_figures_include_figure_5(tmp_path):
    from pendubot.run import plots
    from pendubot.run.runner import run_scenario
    short = {"experiment.stop_s": 0.1}
    noisy = run_scenario(load_scenario(SCENARIO_DIR / "lqr_noisy.toml", short), warn=lambda m: None)
    lqg = run_scenario(load_scenario(SCENARIO_DIR / "lqg.toml", short), warn=lambda m: None)
    files = plots.paper_figures(noisy, lqg, tmp_path)
    assert [f.name[:4] for f in files] == ["fig4", "fig5", "fig6", "fig7", "fig8", "fig9"]
    assert (tmp_path / "fig5_block_diagram.png").read_bytes()[:8] == PNG


@pytest.mark.fast
def test_an_output_that_cannot_be_written_is_one_line_before_drawing(tmp_path, capsys):
    lqg = str(SCENARIO_DIR / "lqg.toml")
    assert main(["diagram", lqg, "-o", str(tmp_path)]) == 2          # a folder
    assert "is a folder; name the PNG" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["diagram", lqg, "-o", str(tmp_path / "file" / "x.png")]) == 2   # a file in the way
    err = capsys.readouterr().err
    assert "is a file, not a folder" in err and "Traceback" not in err
    assert main(["diagram", lqg, "-o", str(tmp_path / "new" / "x.png")]) == 0    # a new folder is made
    assert (tmp_path / "new" / "x.png").read_bytes()[:8] == PNG


@pytest.mark.fast
def test_an_ssp_archive_draws_the_wiring_it_holds(tmp_path, capsys):
    from pendubot.interop.ssp_export import export_ssp
    from pendubot.interop.ssp_import import import_ssp
    archive = export_ssp(SCENARIO_DIR / "lqg.toml", tmp_path / "lqg.ssp")
    toml, ssp = block_layout(SCENARIO_DIR / "lqg.toml"), block_layout(import_ssp(archive, warn=lambda m: None))
    assert [(b.name, b.model, b.feedthrough, b.held) for b in ssp.boxes] == [
        (b.name, b.model, b.feedthrough, b.held) for b in toml.boxes]
    assert {(a.source, a.target): a.pairs for a in ssp.arrows} == {(a.source, a.target): a.pairs for a in toml.arrows}
    assert main(["diagram", str(archive), "-o", str(tmp_path / "ssp.png")]) == 0
    assert (tmp_path / "ssp.png").read_bytes()[:8] == PNG
