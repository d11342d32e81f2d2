"""Integration order on the spiral: FESD against standard time stepping.

Simulates the spiral of fesd-method.md §8 (switch at t = 1, exact final
state known) over a sweep of step sizes for several Runge–Kutta schemes,
with FESD and with standard time stepping on the same grid, and prints the
error at T, the switch-time error and the observed order (least-squares
slope of log error over log h; `fesd.gallery.lecture.order_sweep`, which the
lecture's integration-order experiment shares). FESD should show the order of the
underlying method; time stepping at most 1.

    python benchmarks/order_sweep.py [--steps 16,24,32,48,64,96,128]
"""

from __future__ import annotations

import argparse

import fesd
from fesd.gallery.lecture import order_sweep

SCHEMES = [
    ("radau_iia", 1),
    ("radau_iia", 2),
    ("radau_iia", 3),
    ("gauss_legendre", 1),
    ("gauss_legendre", 2),
    ("gauss_legendre", 3),
    ("lobatto_iiia", 3),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", default="16,24,32,48,64,96,128")
    args = parser.parse_args()
    steps = [int(s) for s in args.steps.split(",")]
    print(f"spiral, 2 elements per step, steps {steps}; error = max|x(T) - x*(T)|")
    header = f"{'scheme':<18}{'method':<15}{'order':>7}{'exp.':>6}   " + "  ".join(
        f"{n:>8d}" for n in steps
    )
    print(header)
    print("-" * len(header))
    for scheme, n_s in SCHEMES:
        expected = fesd.tableau(scheme, n_s).order
        for use_fesd in (True, False):
            res = order_sweep(scheme, n_s, use_fesd, steps)
            name = f"{scheme} {n_s}"
            method = "FESD" if use_fesd else "time stepping"
            errs = "  ".join(f"{e:8.1e}" for e in res["errors"])
            exp = f"{expected:d}" if use_fesd else "<=1"
            print(f"{name:<18}{method:<15}{res['order']:7.2f}{exp:>6}   {errs}")
    print("\nnan: a step failed (reported in the result's status).")
    print(
        "radau_iia 1 (implicit Euler) is pre-asymptotic here: its damping of the 2 pi\n"
        "rotation keeps the radius below 1 for too long (0.887 at t = 1 with 128 steps),\n"
        "so the switch comes late (t = 1.136) and the phase error at T is O(1)."
    )


if __name__ == "__main__":
    main()
