"""Stewart–Anitescu OCP: FESD finds the optimum, time stepping and smoothing do not.

    minimize    int_0^2 x(t)^2 dt + (x(2) - 5/3)^2
    subject to  xdot = 2 - sign(x),   -6 <= x(0) <= 0

The optimal initial state x0* = (9 - sqrt(417))/8 and value V* are known in
closed form. The same discretisation (one control interval, 25 finite
elements, Gauss–Legendre with n_s = 2) is solved with FESD, standard time
stepping (fixed step sizes) and the smoothing baseline, each from constant
initial guesses x(t) = x0 guess in [-2, -0.8] (seven by default, --guesses).
Time stepping and smoothing converge to spurious solutions of their discrete
problems; FESD's switch detection removes them.

Run:  python examples/stewart_anitescu.py [--guesses N]
"""

import argparse

import numpy as np

from fesd.gallery.ocp_examples import (
    V_STAR,
    X0_STAR,
    compare_stewart_anitescu,
    format_guess_table,
    format_verdicts,
)

METHODS = ("fesd", "time_stepping", "smoothing")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--guesses", type=int, default=7, help="number of initial guesses in [-2, -0.8]"
    )
    args = parser.parse_args()
    if args.guesses < 1:
        parser.error(f"--guesses: expected an integer >= 1, got {args.guesses}")

    print(f"exact optimum: x0* = {X0_STAR:.11f}, V* = {V_STAR:.11f}\n")
    guesses = np.linspace(-2.0, -0.8, args.guesses)
    rows = compare_stewart_anitescu(
        METHODS, guesses, scheme="gauss_legendre", n_stages=2, n_elements=25
    )
    print(format_guess_table(rows))
    print()
    print(format_verdicts(rows))
    total = sum(r["solve_time"] for r in rows)
    print(f"\n{len(rows)} solves in {total:.1f} s")


if __name__ == "__main__":
    main()
