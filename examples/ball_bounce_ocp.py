"""Optimal control through impacts: a ball with a thrust, brought to rest at a height by bouncing.

A ball (``e = 0.8``) under gravity with a vertical thrust ``u``, from rest at
``y = 1`` to rest at ``y = 0.8`` at ``T = 1.2``, minimising ``int_0^T u^2 dt``
in physical time. Free fall alone would need a large thrust to stop the ball
in the air; the optimum found lets it bounce. The elastic impacts use the
switched auxiliary dynamics (``TimeFreezingOptions(elastic="switched")``:
compression at the rate ``a``, restitution at ``e^2 a``), which are
piecewise polynomial, so FESD integrates them exactly; the speed of time
makes room for them in their control intervals while the control grid stays
equidistant in physical time. The event-driven referee replays the optimal
controls. The problem is written in `fesd.gallery.ocp_examples.ball_thrust_ocp`
(shared with the tests and benchmarks/contact.py).

Run:  python examples/ball_bounce_ocp.py [--plot ball_bounce.png]
"""

import argparse

import numpy as np

from fesd.contact.plot import plot_contact
from fesd.gallery import ocp_examples

T = ocp_examples.BALL_THRUST["t_final"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plot", help="write a plot to this file")
    args = parser.parse_args()

    ball = ocp_examples.ball_thrust_model()
    # The guess: the uncontrolled motion (free fall and bounces), by the referee.
    ocp, guess = ocp_examples.ball_thrust_ocp(model=ball)
    res = ocp.solve(**guess)
    print(f"{res.status}: {res.message}, cost {res.cost:.8f}")
    print("controls u    ", np.array2string(res.u.ravel(), precision=4))
    print("speed of time ", np.array2string(res.speed, precision=4))
    print("impacts at t =", np.array2string(res.impact_times, precision=10))
    ref, error = ocp_examples.contact_referee(ball, res, [1.0], [0.0], T)
    print(
        f"referee: impacts at {np.array2string(ref.event_times('impact'), precision=10)}, "
        f"terminal error {error:.1e}"
    )
    print(f"physical control grid off by {res.grid_error:.1e}")
    if args.plot:
        plot_contact(res, args.plot, title="ball with thrust: bouncing to rest at 0.8 m")
        print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
