"""Memory kept per instantiate/free cycle of each FMU, in a host without Python (C) and in fmpy.

    .venv/bin/python benchmarks/fmu_instance_leak.py [--cycles 1500] [--fmus fmus]

C host: native/fmi2_fuzz.c --leak N (instantiate, setupExperiment, enter/exit initialization, 10 doSteps,
terminate, free; RSS after a 20-cycle warm-up and at the end). fmpy: the same cycle through pendubot.fmi.harness in
this process, one unzip folder. The figure is (RSS at the end - RSS after the warm-up) / cycles, in KiB: what
stays is what pythonfmu's class lookup leaks on every fmi2Instantiate (see native/README.md, "Memory").
"""
import argparse
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
MODELS = ("PendubotPlant", "NoiseSource", "KalmanEstimator", "LqrGain")
WARMUP = 20


def rss_kib():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * 4


def c_host_kib_per_cycle(fuzz, fmu, folder, cycles):
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(folder)
    guid = re.search(r'guid="([^"]+)"', (folder / "modelDescription.xml").read_text()).group(1)
    out = subprocess.run([str(fuzz), "--leak", str(cycles), str(folder), fmu.stem, guid], env={},
                         capture_output=True, text=True, check=True).stdout
    return float(re.search(r'"kib_per_cycle":([0-9.eE+-]+)', out).group(1))


def fmpy_kib_per_cycle(fmu, folder, cycles):
    from pendubot.fmi.harness import FmuHarness

    def cycle():
        harness = FmuHarness(fmu, unzip_dir=folder)
        harness.initialize()
        for _ in range(10):
            harness.step(0.01)
        harness.close()

    for _ in range(WARMUP):
        cycle()
    before = rss_kib()
    for _ in range(cycles):
        cycle()
    return (rss_kib() - before) / cycles


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=1500)
    parser.add_argument("--fmus", type=Path, default=ROOT / "fmus", help="folder with the four .fmu files")
    args = parser.parse_args()
    from pendubot.build import native_proxy
    with tempfile.TemporaryDirectory() as tmp:
        tools = Path(tmp) / "tools"
        native_proxy.compile_proxy(tools)
        print(f"KiB kept per instantiate/free cycle, {args.cycles} cycles after {WARMUP} (FMUs from {args.fmus})")
        print(f"{'FMU':<16} {'C host':>8} {'fmpy':>8}")
        for model in MODELS:
            fmu = args.fmus / f"{model}.fmu"
            c = c_host_kib_per_cycle(tools / "fmi2_fuzz", fmu, Path(tmp) / "c" / model, args.cycles)
            py = fmpy_kib_per_cycle(fmu, Path(tmp) / "fmpy" / model, args.cycles)
            print(f"{model:<16} {c:8.2f} {py:8.2f}")


if __name__ == "__main__":
    main()
