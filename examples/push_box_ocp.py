"""Optimal control through contact in physical time: push a box with friction to a target.

A box resting on the ground (``e = 0``, ``mu = 0.3``) is pushed by a
horizontal force ``u`` from ``x = 0`` to rest at ``x = 1`` at ``T = 2``,
minimising ``int_0^T u^2 dt``. `fesd.contact.ContactOcp` writes the problem in
physical time: it adds the speed of time as a control and the clock
constraints that keep the control grid equidistant in physical time (in
persistent contact the clock of the time-freezing reformulation runs slower,
and the speed of time makes up for it). The optimum sticks while the force
is below ``mu g``, slides, and sticks again inside a control interval; FESD
places that on an element boundary. The optimal controls are then replayed
by the event-driven referee, independent of time-freezing, and the terminal
states compared; standard time stepping on the same grid is shown too. The
problem is written in `fesd.gallery.ocp_examples.push_box_ocp` (shared with
the tests and benchmarks/contact.py).

Run:  python examples/push_box_ocp.py [--intervals 8] [--plot push_box.png]
"""

import argparse

import numpy as np

from fesd.contact.plot import plot_contact
from fesd.gallery import ocp_examples

T = ocp_examples.PUSH_BOX["t_final"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--intervals", type=int, default=8, help="control intervals")
    parser.add_argument("--plot", help="write a plot to this file")
    args = parser.parse_args()

    box = ocp_examples.push_box_model()
    results = {}
    for method in ("fesd", "time_stepping"):
        ocp, guess = ocp_examples.push_box_ocp(method, args.intervals, model=box)
        res = ocp.solve(**guess)
        ref, error = ocp_examples.contact_referee(box, res, [0, 0], [0, 0], T)
        results[method] = (res, ref, error)
        print(
            f"{method:>13}: {res.status}, cost {res.cost:.10f}, "
            f"terminal error by the referee {error:.1e}, "
            f"physical control grid off by {res.grid_error:.1e}"
        )
    res, ref, error = results["fesd"]
    print("controls u      ", np.array2string(res.u.ravel(), precision=4))
    print("speed of time   ", np.array2string(res.speed, precision=4))
    for ph in res.phases:
        print(f"  {ph.kind:<9} t = [{ph.t_start:.10f}, {ph.t_end:.10f}]")
    print(f"referee's stick events: {np.array2string(ref.event_times('stick'), precision=10)}")
    ratio = results["time_stepping"][2] / max(error, 1e-16)
    print(f"accuracy ratio (time stepping / FESD terminal error): {ratio:.1e}")
    if args.plot:
        plot_contact(res, args.plot, title="pushing a box with friction (FESD optimum)")
        print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
