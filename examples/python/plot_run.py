#!/usr/bin/env python3
"""Plots a run's run.csv (`host-sim run`, `hil`, `pil`) into DIR/run.png.

    target/py-venv/bin/python examples/python/plot_run.py out/first

Four panels against time: the cart position and the pendulum angle with the controller's
reference model (the run's rms errors are against it), the tip acceleration y3, and the two
inputs. Only matplotlib is needed (the venv `bash .ci/test` makes has it). The columns are
described in docs/cli.md ("run.csv").
"""

import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(argv):
    if len(argv) != 2:
        sys.exit("usage: plot_run.py DIR  (the --out directory of a run: DIR/run.csv)")
    path = os.path.join(argv[1], "run.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    col = lambda name: [float(r[name]) for r in rows]  # noqa: E731
    t = col("t_s")
    closed = "x_ref_m" in rows[0]
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True, constrained_layout=True)
    ax[0].plot(t, col("x_m"), label="x")
    ax[1].plot(t, [math.degrees(v) for v in col("theta_rad")], label="theta")
    if closed:
        ax[0].plot(t, col("x_ref_m"), "k--", label="reference model")
        ax[1].plot(t, [math.degrees(v) for v in col("theta_ref_rad")], "k--", label="reference model")
    ax[2].plot(t, col("y3_m_s2"), label="y3 (sensed)")
    ax[3].plot(t, col("u1_v"), label="u1 (V)")
    ax[3].plot(t, col("u2_n"), label="u2 (N)")
    for a, label in zip(ax, ["cart x (m)", "theta (deg)", "tip acceleration (m/s^2)", "inputs"]):
        a.set_ylabel(label)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right")
    ax[3].set_xlabel("time (s)")
    fig.suptitle(f"{path}")
    out = os.path.join(argv[1], "run.png")
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv)
