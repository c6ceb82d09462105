"""python -m fip_hil --controller lqg|template --service S [--session TOKEN] ...

Attaches to the HIL rig `S` (started first, or after: `host-sim hil --attach --external ...`),
answers the hello of the run with session TOKEN and every sample, and exits when the run ends.
"""

import argparse
import os
import sys
import time

from . import coefficients, node, wire
from .lqg import Lqg
from .template import Template


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m fip_hil", description=__doc__.splitlines()[0])
    p.add_argument("--controller", choices=["lqg", "template"], default="lqg")
    p.add_argument("--service", default="fip/hil")
    p.add_argument("--iox-prefix", default="iox2_")
    p.add_argument("--session", help="serve only the run with this token (16 hex digits)")
    p.add_argument("--design", help="a `host-sim design --json` output (default: run host-sim)")
    p.add_argument("--host-sim", default=os.environ.get("HOST_SIM"),
                   help="the host-sim to ask for the design (default: PATH, else this repo's build)")
    p.add_argument("--params", help="lqg: design for this plant file (as `hil --design-for params`)")
    p.add_argument("--u1-max-v", type=float, default=1000.0)
    p.add_argument("--u2-max-n", type=float, default=1000.0)
    p.add_argument("--mode", default="lqg", choices=sorted(wire.MODES), help="template: mode it answers")
    p.add_argument("--arith", choices=["float64", "float32", "exact"], default="float64",
                   help="lqg: numpy float64, numpy float32, or f32 in the firmware's order (bit-identical)")
    p.add_argument("--serve", action="store_true", help="serve run after run (default: exit after one)")
    p.add_argument("--idle-exit-s", type=float, default=60.0, help="exit after this long without a sample")
    a = p.parse_args(argv)
    session = int(a.session, 16) if a.session else None
    if a.controller == "lqg":
        c = coefficients.load(a.design, a.host_sim, a.params)
        ctl = Lqg(c, a.u1_max_v, a.u2_max_n, arith=a.arith)
        spec = node.Spec("lqg", a.u1_max_v, a.u2_max_n, coefficients.handshake_hash(c),
                         wire.ORIGIN_EXTERNAL, session)
    else:
        ctl = Template(a.mode, a.u1_max_v, a.u2_max_n)
        spec = node.Spec(a.mode, a.u1_max_v, a.u2_max_n, 0, wire.ORIGIN_EXTERNAL, session)
    rig = node.Rig(a.service, a.iox_prefix, f"fip-{ctl.name}")
    print(
        f"{ctl.name}: pid {os.getpid()} on {a.service!r}, mode {spec.mode}, "
        f"coefficients {spec.coefficients_hash:016x}"
        + (f", session {session:016x}" if session else ", any session"),
        file=sys.stderr,
    )
    t0 = time.monotonic()
    why, st = node.serve(ctl, spec, rig, once=not a.serve, idle_exit_s=a.idle_exit_s)
    wall = time.monotonic() - t0
    mean_us = st.step_s_sum / st.answered * 1e6 if st.answered else 0.0
    print(
        f"{ctl.name}: {why}; {st.answered} samples answered, {st.refused} refused, "
        f"{st.lost} lost, {st.sessions} session(s), step mean {mean_us:.1f} us, "
        f"max {st.step_s_max * 1e6:.0f} us, {wall:.1f} s",
        file=sys.stderr,
    )
    rig.close()
    ok = why in ("session ended", "the plant left") and st.answered > 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
