"""The FMUs' sources as one package: pendubot.src.plant_src, pendubot.src.controller_src, pendubot.src.fmu_runtime.

Installed, this folder holds them (pyproject.toml's package-dir). In the checkout they are its top-level folders,
where they are edited and built from: this package then looks there. Inside an FMU the same files sit in the same
folders under the FMU's own package (pendubot.build.bundle), so their relative imports (`from ..common import lqr`,
`from ...plant_src import dynamics`) work in all three places.
"""
from pendubot import CHECKOUT, SOURCE_ROOT

if CHECKOUT:
    __path__ = [str(SOURCE_ROOT)]
