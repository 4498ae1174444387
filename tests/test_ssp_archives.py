"""Archives from other tools (issue 21): SSP import reads an archive as it was checked, and FMU extraction leaves
nothing behind (pendubot/interop/ssp_archive.py, ssp_import.py, ssp_format.py; pendubot/cosim/instances.py,
pendubot/fmi/harness.py).

- the SSD that is parsed is the one that was validated: a second member with the same path ('./X', or 'X' twice)
  is refused, and so is every path that leaves the archive ('..', absolute, backslash, a symbolic link), in member
  names, component sources and parameter binding sources;
- an SSD or .ssv in ISO-8859-1 or UTF-16 (declaration, BOM) reads as the UTF-8 one;
- size and ratio limits from the central directory, and the bytes written bounded while streaming;
- no temporary folder is left by any refused import, nor by an FMU that fmpy refuses to extract;
- SSP component names with dots or spaces run under legal instance names.
Real archives, written here with zipfile from a real export; real FMUs from fmus/.
"""
import copy
import json
import os
import shutil
import stat
import struct
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from pendubot.cosim.instances import extracted
from pendubot.cosim.scenario import ScenarioError
from pendubot.fmi.harness import FmuHarness
from pendubot.interop.ssp_archive import ArchiveLimits, SspArchive
from pendubot.interop.ssp_export import export_ssp
from pendubot.interop.ssp_format import NSMAP, PB_NS
from pendubot.interop.ssp_import import import_ssp
from pendubot.run.runner import run_scenario

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parent.parent
SSD = "SystemStructure.ssd"
QUIET = dict(warn=lambda message: None)


@pytest.fixture(scope="module")
def lqr_ssp(tmp_path_factory):
    return export_ssp(ROOT / "scenarios" / "lqr_nominal.toml", tmp_path_factory.mktemp("ssp") / "lqr.ssp", **QUIET)


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """A private temporary folder for tempfile (what TMPDIR sets), empty at the start."""
    folder = tmp_path / "tmpdir"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def repack(src, dst, edit=None, extra=(), drop=()):
    """Copy an .ssp: SystemStructure.ssd passed through edit(root element) -> bytes (or None: unchanged), members
    in drop left out, then extra (ZipInfo or name, bytes) appended."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zo:
        for item in zi.infolist():
            if item.filename in drop:
                continue
            data = zi.read(item.filename)
            if item.filename == SSD and edit is not None:
                data = edit(etree.fromstring(data))
            zo.writestr(item, data)
        for name, data in extra:
            zo.writestr(name, data)
    return dst


def xml(root, encoding="UTF-8"):
    return etree.tostring(root, xml_declaration=True, encoding=encoding)


def with_stop_time(stop):
    def edit(root):
        root.find("ssd:DefaultExperiment", NSMAP).set("stopTime", stop)
        return xml(root)
    return edit


def refused(ssp, match, private_tmp, **kwargs):
    """import_ssp(ssp) raises ScenarioError matching `match`, one line naming the archive; nothing is left in the
    private temporary folder."""
    with pytest.raises(ScenarioError, match=match) as info:
        import_ssp(ssp, **QUIET, **kwargs)
    message = str(info.value)
    assert str(ssp) in message and "\n" not in message, message
    assert list(private_tmp.iterdir()) == []
    return message


# --- 1. the bytes that were validated, paths that stay inside ------------------------------------------------------
@pytest.mark.filterwarnings("ignore:Duplicate name")   # zipfile warns when writing the same name twice
def test_a_second_system_structure_is_refused_not_parsed(lqr_ssp, tmp_path, private_tmp):
    """Before: the validated member was SystemStructure.ssd, the parsed file the one ./SystemStructure.ssd wrote
    over it (stopTime 0.5 instead of 4.0)."""
    with zipfile.ZipFile(lqr_ssp) as zf:
        second = with_stop_time("0.5")(etree.fromstring(zf.read(SSD)))
    for i, name in enumerate(["./SystemStructure.ssd", "SystemStructure.ssd"]):
        ssp = repack(lqr_ssp, tmp_path / f"two_{i}.ssp", extra=[(name, second)])
        message = refused(ssp, "same path as another member", private_tmp)
        assert name in message
    assert import_ssp(lqr_ssp, extract_dir=tmp_path / "ok", **QUIET).stop_s == 4.0


@pytest.mark.parametrize("name, rule", [
    ("../outside.txt", r"contains '\.\.'"),
    ("resources/../../outside.txt", r"contains '\.\.'"),
    ("/etc/outside.txt", "absolute path"),
    ("C:/outside.txt", "absolute path"),
    ("resources\\..\\outside.txt", "backslash"),
    ("resources//LqrGain.fmu", "same path as another member"),
])
def test_member_paths_must_stay_inside_the_archive(lqr_ssp, tmp_path, private_tmp, name, rule):
    ssp = repack(lqr_ssp, tmp_path / "bad.ssp", extra=[(name, b"x")])
    assert repr(name) in refused(ssp, rule, private_tmp)


def test_symbolic_links_are_refused(lqr_ssp, tmp_path, private_tmp):
    link = zipfile.ZipInfo("resources/link.fmu")
    link.create_system = 3
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    ssp = repack(lqr_ssp, tmp_path / "link.ssp", extra=[(link, b"/etc/passwd")])
    refused(ssp, "symbolic link", private_tmp)


def _bind_lqr_from(source):
    """An SSD edit: the lqr component's values from a parameter binding with this source instead of inline."""
    def edit(root):
        comp = root.find("ssd:System/ssd:Elements/ssd:Component[@name='lqr']", NSMAP)
        binding = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", NSMAP)
        binding.remove(binding.find("ssd:ParameterValues", NSMAP))
        binding.set("source", source)
        return xml(root)
    return edit


@pytest.mark.parametrize("source, rule", [
    ("../lqr.ssv", r"contains '\.\.'"),
    ("/tmp/lqr.ssv", "absolute path"),
    ("file:///tmp/lqr.ssv", "URI with a scheme"),
    ("resources/missing.ssv", "not a file in the archive"),
])
def test_binding_sources_must_be_members(lqr_ssp, tmp_path, private_tmp, source, rule):
    """Before: a source was resolved on disk, next to the extracted SSD, so '../lqr.ssv' read a file outside."""
    (tmp_path / "lqr.ssv").write_text("<not-read/>")
    ssp = repack(lqr_ssp, tmp_path / "src.ssp", edit=_bind_lqr_from(source))
    message = refused(ssp, rule, private_tmp)
    assert "component 'lqr': parameter source" in message


def test_component_sources_must_be_members(lqr_ssp, tmp_path, private_tmp):
    def edit(root):
        root.find("ssd:System/ssd:Elements/ssd:Component[@name='lqr']", NSMAP).set("source", "../LqrGain.fmu")
        return xml(root)
    shutil.copy(ROOT / "fmus" / "LqrGain.fmu", tmp_path / "LqrGain.fmu")
    refused(repack(lqr_ssp, tmp_path / "comp.ssp", edit=edit), r"component 'lqr': source '\.\./LqrGain\.fmu' "
                                                               r"contains '\.\.'", private_tmp)


# --- 2. encodings ---------------------------------------------------------------------------------------------------
def _lqr_set(root):
    comp = root.find("ssd:System/ssd:Elements/ssd:Component[@name='lqr']", NSMAP)
    return comp.find("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet", NSMAP)


@pytest.mark.parametrize("encoding", ["ISO-8859-1", "UTF-16"])
def test_ssd_and_ssv_in_other_encodings_read_as_utf8(lqr_ssp, tmp_path, encoding):
    """Before: UnicodeDecodeError (the SSD was read as UTF-8 text whatever it declared)."""
    title = "Pendübot LQR, ±0.01 rad"
    with zipfile.ZipFile(lqr_ssp) as zf:
        root = etree.fromstring(zf.read(SSD))
    root.find(f"ssd:Annotations/ssc:Annotation/{{{PB_NS}}}Scenario", NSMAP).set("title", title)
    pset = copy.deepcopy(_lqr_set(root))
    inline = repack(lqr_ssp, tmp_path / "inline.ssp", edit=lambda r: xml(root, encoding))
    external = repack(lqr_ssp, tmp_path / "external.ssp",
                      edit=lambda r: _bind_lqr_from("resources/lqr%20values.ssv")(root),
                      extra=[("resources/lqr values.ssv", xml(pset, encoding))])
    with zipfile.ZipFile(inline) as zf:
        raw = zf.read(SSD)
    with pytest.raises(UnicodeDecodeError):
        raw.decode("utf-8")   # really not UTF-8
    reference = import_ssp(lqr_ssp, extract_dir=tmp_path / "ref", **QUIET)
    for ssp in (inline, external):
        scenario = import_ssp(ssp, extract_dir=tmp_path / ssp.stem, **QUIET)
        assert scenario.title == title
        assert scenario.components["lqr"].values == reference.components["lqr"].values


# --- 3. limits ------------------------------------------------------------------------------------------------------
def test_a_zero_filled_member_is_refused_from_the_central_directory(lqr_ssp, tmp_path, private_tmp):
    """Before: everything was extracted (a 1.5 MB archive wrote 1.1 GB). The ratio is read from the central
    directory, so nothing is written."""
    ssp = repack(lqr_ssp, tmp_path / "zeros.ssp", extra=[("resources/zeros.bin", bytes(4 << 20))])
    message = refused(ssp, r"member 'resources/zeros\.bin' expands \d+ times .* over the limit of 200 "
                           r"\(ArchiveLimits\.ratio\)", private_tmp)
    assert ssp.stat().st_size < 1 << 20


def test_the_total_size_limit(lqr_ssp, tmp_path, private_tmp):
    refused(lqr_ssp, r"member '.*' brings the uncompressed size to [\d,]+ bytes, over the limit of 100,000 "
                     r"\(ArchiveLimits\.total_bytes\)", private_tmp, limits=ArchiveLimits(total_bytes=100_000))


def _understate_size(ssp, member, size):
    """Rewrite the central directory entry (and local header) of member to declare `size` uncompressed bytes."""
    data = bytearray(ssp.read_bytes())
    with zipfile.ZipFile(ssp) as zf:
        info = zf.getinfo(member)
    struct.pack_into("<I", data, info.header_offset + 22, size)      # local file header: uncompressed size
    pos = data.find(b"PK\x01\x02")
    while pos != -1:                                                  # central directory entries
        name_len = struct.unpack_from("<H", data, pos + 28)[0]
        if data[pos + 46:pos + 46 + name_len].decode() == member:
            struct.pack_into("<I", data, pos + 24, size)
        pos = data.find(b"PK\x01\x02", pos + 46)
    ssp.write_bytes(bytes(data))


def test_declared_sizes_are_not_trusted_while_streaming(lqr_ssp, tmp_path, private_tmp):
    """A central directory that understates a member (1,000 bytes for a 240 kB FMU) passes the checks made from
    it, but extraction writes no more than it declared and stops with an error naming the member."""
    ssp = tmp_path / "understated.ssp"
    shutil.copy(lqr_ssp, ssp)
    _understate_size(ssp, "resources/LqrGain.fmu", 1000)
    with SspArchive(ssp) as archive:
        assert archive.members["resources/LqrGain.fmu"].file_size == 1000
        with pytest.raises(ScenarioError, match=r"member 'resources/LqrGain\.fmu' cannot be read .*damaged"):
            archive.extract("resources/LqrGain.fmu", tmp_path / "out")
    assert (tmp_path / "out" / "resources" / "LqrGain.fmu").stat().st_size <= 1000
    refused(ssp, r"member 'resources/LqrGain\.fmu' cannot be read", private_tmp)


# --- 4. no temporary folder left ------------------------------------------------------------------------------------
def test_a_refused_import_into_a_new_folder_removes_it(lqr_ssp, tmp_path, private_tmp):
    ssp = repack(lqr_ssp, tmp_path / "two.ssp", extra=[("./SystemStructure.ssd", b"<x/>")])
    refused(ssp, "same path", private_tmp, extract_dir=tmp_path / "new")
    assert not (tmp_path / "new").exists()
    refused(tmp_path / "missing.ssp", "not a readable .ssp", private_tmp)
    (tmp_path / "not_a_zip.ssp").write_text("hello")
    refused(tmp_path / "not_a_zip.ssp", "not a readable .ssp", private_tmp)


@pytest.fixture
def refused_fmu(tmp_path):
    """fmus/LqrGain.fmu with one more member, whose name fmpy refuses to extract (a backslash)."""
    bad = tmp_path / "LqrGainBad.fmu"
    shutil.copy(ROOT / "fmus" / "LqrGain.fmu", bad)
    with zipfile.ZipFile(bad, "a") as zf:
        zf.writestr("resources\\note.txt", "x")
    return bad


def test_an_fmu_fmpy_refuses_leaves_no_folder(refused_fmu, private_tmp):
    """Before: every run left an empty pendubot_<Model>_ folder (instances.extracted) or fmpy's tmp folder
    (FmuHarness)."""
    with pytest.raises(ScenarioError, match=r"LqrGainBad\.fmu: the FMU cannot be extracted \(Illegal path"):
        extracted(refused_fmu)
    assert list(private_tmp.iterdir()) == []
    with pytest.raises(Exception, match="Illegal path"):
        FmuHarness(refused_fmu)
    assert list(private_tmp.iterdir()) == []
    with FmuHarness(ROOT / "fmus" / "LqrGain.fmu") as fmu:   # a good FMU: its folder, removed on close
        assert len(list(private_tmp.iterdir())) == 1
        assert fmu.initialize() == 0
    assert list(private_tmp.iterdir()) == []


# --- 5. component names ---------------------------------------------------------------------------------------------
def _renamed(names):
    """An SSD edit renaming components (SSP names) everywhere the SSD names them."""
    def edit(root):
        for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NSMAP):
            comp.set("name", names.get(comp.get("name"), comp.get("name")))
        for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NSMAP):
            for end in ("startElement", "endElement"):
                c.set(end, names.get(c.get(end), c.get(end)))
        ours = root.find(f"ssd:Annotations/ssc:Annotation/{{{PB_NS}}}Scenario", NSMAP)
        for record in ours.iterfind(f"{{{PB_NS}}}Record"):
            inst, _, var = record.get("variable").partition(".")
            record.set("variable", f"{names.get(inst, inst)}.{var}")
        metrics = ours.find(f"{{{PB_NS}}}Metrics")
        values = json.loads(metrics.text)
        values["plant"] = names.get(values["plant"], values["plant"])
        inst, _, var = values["torque"].partition(".")
        values["torque"] = f"{names.get(inst, inst)}.{var}"
        metrics.text = json.dumps(values)
        return xml(root)
    return edit


@pytest.mark.parametrize("names, legal", [
    ({"plant": "the plant", "lqr": "ctl.lqr"}, {"plant": "the_plant", "lqr": "ctl_lqr"}),
    ({"plant": "ctl_lqr", "lqr": "ctl.lqr"}, {"plant": "ctl_lqr", "lqr": "ctl_lqr_2"}),
    ({"plant": "1st plant", "lqr": "lqr"}, {"plant": "_1st_plant", "lqr": "lqr"}),
])
def test_component_names_with_dots_or_spaces_run_under_legal_names(lqr_ssp, tmp_path, names, legal):
    """Before: "target 'ctl.lqr.q1' must be inst.variable with inst one of ['ctl.lqr', ...]"."""
    ssp = repack(lqr_ssp, tmp_path / "names.ssp", edit=_renamed(names))
    notes = []
    scenario = import_ssp(ssp, extract_dir=tmp_path / "x", warn=notes.append)
    assert sorted(scenario.components) == sorted(legal.values())
    renamed = {names[k] for k in names if names[k] != legal[k]}
    assert len(notes) == len(renamed) and all(f"runs as '{legal[k]}'" in " ".join(notes) for k in names
                                               if names[k] != legal[k])
    original = run_scenario(ROOT / "scenarios" / "lqr_nominal.toml", **QUIET)
    result = run_scenario(scenario, **QUIET)
    assert result.status == original.status == "ok", result.error
    for signal, values in original.signals.items():
        inst, _, var = signal.partition(".")
        assert np.array_equal(result.signals[f"{legal[inst]}.{var}"], values), signal


# --- 7. an archive as a runnable Scenario ---------------------------------------------------------------------------
def test_import_ssp_takes_overrides_like_load_scenario(lqr_ssp, tmp_path):
    scenario = import_ssp(lqr_ssp, extract_dir=tmp_path / "x", overrides={"lqr.K1": -50.0}, **QUIET)
    assert scenario.components["lqr"].values["K1"] == -50.0 and scenario.path == lqr_ssp
    with pytest.raises(ScenarioError, match="unknown component 'ctl'"):
        import_ssp(lqr_ssp, extract_dir=tmp_path / "y", overrides={"ctl.K1": -50.0}, **QUIET)


def test_a_process_that_imports_and_runs_an_archive_leaves_its_tmpdir_as_it_was(lqr_ssp, tmp_path):
    """With TMPDIR set for a whole process: a refused import, then an import and a run; at exit the folder holds
    what it held before (nothing)."""
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    bad = repack(lqr_ssp, tmp_path / "bad.ssp", extra=[("./SystemStructure.ssd", b"<x/>")])
    script = tmp_path / "run_archive.py"
    script.write_text(f"""
from pendubot.cosim.scenario import ScenarioError
from pendubot.interop.ssp_import import import_ssp
from pendubot.run.runner import run_scenario
try:
    import_ssp({str(bad)!r})
except ScenarioError as exc:
    print("refused:", exc)
result = run_scenario(import_ssp({str(lqr_ssp)!r}), warn=lambda m: None)
print("samples:", len(result.time))
""")
    before = sorted(tmpdir.iterdir())
    env = dict(os.environ, TMPDIR=str(tmpdir))
    done = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "refused:" in done.stdout and "samples: 401" in done.stdout, done.stdout
    assert sorted(tmpdir.iterdir()) == before == []
