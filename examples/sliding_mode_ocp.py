"""Sliding-mode OCP: FESD vs standard time stepping on the same grid.

    minimize    int_0^4 u'u + v'v dt
    subject to  qdot = -sign(c(q)) + v,  vdot = u,   x = (q, v) in R^4
                c(q) = (q1 + 0.15 q2^2, 0.05 q1^3 + q2)
                x(0) = (2pi/3, pi/3, 0, 0),  q(4) = (-pi/6, -pi/4)
                -2 <= v <= 2,  -10 <= u <= 10

The optimal trajectory reaches sliding modes on the switching surfaces
c1 = 0 and c2 = 0 and leaves them again. Both methods use 6 control intervals with 2 finite
elements each (Radau IIA, n_s = 3). Their optimal controls are then applied
to an independent event-driven reference integration (`fesd.reference`, not
fesd's discretisation): the terminal error there shows how well each
solution really steers the nonsmooth system to the target.

FESD is then run again with the Heaviside step reformulation instead of
Stewart's (`fesd.reformulation`): the same optimum, judged the same way.

Run:  python examples/sliding_mode_ocp.py [--plot sliding_mode_ocp.png]
"""

import argparse

from fesd.gallery.ocp_examples import compare_sliding_mode, format_table, sliding_mode_plot_data
from fesd.plot import plot_ocp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--plot",
        default="sliding_mode_ocp.png",
        help="figure comparing the two solutions (format by extension: .png, .pdf, .svg, ...)",
    )
    args = parser.parse_args()

    print("Sliding-mode OCP: FESD vs standard time stepping on the same grid\n")
    rows = compare_sliding_mode(
        ("fesd", "time_stepping"), n_intervals=6, n_elements=2, scheme="radau_iia", n_stages=3
    )
    print(format_table(rows))

    # Both solutions, their reference re-simulations, target, bounds, switches, steps.
    plot_ocp(
        **sliding_mode_plot_data(rows),
        path=args.plot,
        title="sliding-mode OCP: 6 intervals \u00d7 2 elements, radau_iia $n_s$ = 3",
    )
    print(f"\nplot written to {args.plot}")

    # The same FESD problem with the Heaviside step reformulation.
    grid = {"n_intervals": 6, "n_elements": 2, "scheme": "radau_iia", "n_stages": 3}
    (stewart,) = (r for r in rows if r["method"] == "fesd")
    (heaviside,) = compare_sliding_mode(("fesd",), reformulation="heaviside", **grid)
    print("\nFESD with each reformulation (terminal error by the reference integrator)")
    for name, row in (("stewart", stewart), ("heaviside", heaviside)):
        print(
            f"  {name:10} {row['status']:7} cost {row['cost']:.10f}  "
            f"terminal error {row['terminal_error']:.1e}  {row['cpu_time']:.2f} s"
        )
    print(f"  |cost difference| {abs(stewart['cost'] - heaviside['cost']):.1e}")


if __name__ == "__main__":
    main()
