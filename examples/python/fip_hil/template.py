"""A controller of your own in the loop: edit `law` below.

It runs as an external controller with its own law: it answers the hello with origin external
and coefficient hash 0, which a plant accepts only when started with `--attach --external`
(docs/protocol.md, "Foreign controllers"). Run it with

    python -m fip_hil --controller template --service S --session TOKEN

and the plant with `host-sim hil --controller lqg --attach --external --service S --session
TOKEN`. `--controller` of the plant says which paper case the run stands for; the template answers
that mode (`--mode`, default lqg), so the plant's limits and mode must match its own.

The plant's metrics (rms x and theta errors) are against the reference trajectory this
controller reports in its telemetry; the template reports none (zeros), so they are the rms of
x and theta themselves.
"""

import numpy as np

from .wire import ActuatorCommand, STATUS_SATURATED

# The rigid LQG's state-feedback gain K (V per m, rad, m/s, rad/s; `host-sim design --json`,
# lqr.k), used by the example law below.
K_EXAMPLE = np.array([-48.76, -187.24, -46.97, -33.04])


class Template:
    """Your controller: `reset` at the start of each run, `law` once per 2 ms sample."""

    name = "py-template"

    def __init__(self, mode="lqg", u1_max_v=1000.0, u2_max_n=1000.0, period_s=0.002):
        self.mode = mode
        self.u1_max_v = u1_max_v
        self.u2_max_n = u2_max_n
        self.d = period_s
        self.reset()

    def reset(self):
        """A new run starts: clear your state here."""
        self.prev = None

    def law(self, t_s, y1_m, y2_rad, y3_m_s2):
        """YOUR CONTROL LAW. Inputs: time (s), cart position (m), pendulum angle from vertical
        (rad), tip acceleration (m/s^2). Returns (u1 in V: cart motor, u2 in N: tip thruster).

        The example: the LQG's gain K on the measured position and angle and their backward
        differences (no estimator); it keeps the rigid plant up from a 10 degree tilt."""
        if self.prev is None:
            self.prev = (y1_m, y2_rad)
        v = ((y1_m - self.prev[0]) / self.d, (y2_rad - self.prev[1]) / self.d)
        self.prev = (y1_m, y2_rad)
        u1 = -float(K_EXAMPLE @ np.array([y1_m, y2_rad, v[0], v[1]]))
        return u1, 0.0

    def step(self, sample) -> ActuatorCommand:
        u1, u2 = self.law(sample.t_us * 1e-6, sample.y1_m, sample.y2_rad, sample.y3_m_s2)
        c1 = min(max(u1, -self.u1_max_v), self.u1_max_v)
        c2 = min(max(u2, -self.u2_max_n), self.u2_max_n)
        cmd = ActuatorCommand()
        cmd.seq = sample.seq
        cmd.t_us = sample.t_us
        cmd.u1_v = c1
        cmd.u2_n = c2
        cmd.status = STATUS_SATURATED if (c1, c2) != (u1, u2) else 0
        return cmd
