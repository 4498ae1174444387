"""The committed fmus/ are what `pendubot build` makes from the current sources (the build is reproducible: a
GUID from the contents, fixed zip timestamps; pendubot/build/fmus.py). Reference: a fresh build into a temporary folder.
"""
import zipfile

import pytest

from pendubot import FMU_DIR
from pendubot.build.fmus import FMU_SOURCES, build_all

pytestmark = pytest.mark.fmu

MODELS = tuple(source.model for source in FMU_SOURCES)
FIX = "run `pendubot build` and commit fmus/"


def members(path):
    with zipfile.ZipFile(path) as archive:
        return {info.filename: archive.read(info.filename) for info in archive.infolist()}


def test_fmus_folder_holds_exactly_the_built_models():
    committed = sorted(p.stem for p in FMU_DIR.glob("*.fmu"))
    assert committed == sorted(MODELS), f"fmus/ holds {committed}, the build makes {sorted(MODELS)}; {FIX}"


@pytest.mark.parametrize("model", MODELS)
def test_committed_fmu_matches_a_fresh_build(built_fmus, model):
    committed_path = FMU_DIR / f"{model}.fmu"
    assert committed_path.is_file(), f"{committed_path} is missing; {FIX}"
    committed, fresh = members(committed_path), members(built_fmus[model])
    assert sorted(committed) == sorted(fresh), (
        f"fmus/{model}.fmu is out of date: members only in fmus/: {sorted(set(committed) - set(fresh))}, "
        f"only in a fresh build: {sorted(set(fresh) - set(committed))}; {FIX}")
    differing = [name for name in sorted(fresh) if committed[name] != fresh[name]]
    assert differing == [], f"fmus/{model}.fmu is out of date with its sources: {differing} differ; {FIX}"


def test_build_is_reproducible(built_fmus, tmp_path):
    # the in-sync check above is only meaningful if two builds of the same sources are byte-identical
    again = {path.stem: path for path in build_all(tmp_path, log=lambda message: None)}
    for model in MODELS:
        assert again[model].read_bytes() == built_fmus[model].read_bytes(), model
