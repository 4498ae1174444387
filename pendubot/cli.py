"""Command line: `pendubot build | design | demo` (see README.md)."""
import argparse
import sys

import numpy as np

from pendubot import FMU_DIR, ROOT


def cmd_build(args):
    from pendubot import build
    build.build_all(args.out)


def cmd_design(args):
    from pendubot import design
    A, B = design.linear_model()
    K = design.lqr_gain(A, B)
    L = design.continuous_kalman_gain(A)
    np.set_printoptions(precision=4, suppress=True)
    print("A =\n", A, "\nB =", B.ravel())
    print("K (continuous LQR, Q = diag(0.01, 0.1, 0.01, 1), R = 1) =", K.ravel())
    print("L (continuous Kalman, Qn = 1e-14 I, Rn = diag(0.001, 0.01)) =\n", L)
    if args.write_defaults:
        print("wrote", design.write_kalman_defaults(ROOT))


def cmd_demo(args):
    from pendubot import demo
    demo.run_demo(args.out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="pendubot", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="rebuild fmus/*.fmu from plant_src/ and controller_src/")
    p.add_argument("--out", default=str(FMU_DIR), help="destination folder (default: fmus/)")
    p.set_defaults(func=cmd_build)
    p = sub.add_parser("design", help="print the design that reproduces the paper's K and L")
    p.add_argument("--write-defaults", action="store_true",
                   help="regenerate controller_src/pendubot_kalman_defaults.py (then run `pendubot build`)")
    p.set_defaults(func=cmd_design)
    p = sub.add_parser("demo", help="closed-loop LQG demo through the four FMUs, with plots")
    p.add_argument("--out", default="results/demo")
    p.set_defaults(func=cmd_demo)
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"pendubot {args.command}: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
