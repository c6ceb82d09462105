#!/usr/bin/env python3
"""Live plot of a fip run's telemetry stream (iceoryx2 publish-subscribe, `fip::Telemetry/v1`).

`host-sim hil` publishes on NAME/telemetry (default `fip/hil/telemetry`), `host-sim run` and
`host-sim pil` with `--telemetry SERVICE`; a record every 10 periods (50 Hz) by default.

    python3 -m venv V && V/bin/pip install iceoryx2==0.10.0 numpy matplotlib
    V/bin/python examples/python/watch_plot.py fip/hil/telemetry             # a window
    V/bin/python examples/python/watch_plot.py --save plot.png --seconds 25  # a file, no window

The record layout is `host-sim/src/telemetry/record.rs` (`LiveRecord`, `#[repr(C)]`, no
padding); this file declares the same fields in the same order, and iceoryx2 refuses the
service if the type name, size or alignment differ. `seq` numbers the records without gaps, so
a jump in it counts records this subscriber lost (its queue overflowed); the last record of a
run has the END flag.
"""

import argparse
import ctypes
import sys
import time

import iceoryx2 as iox2

TYPE_NAME = "fip::Telemetry/v1"
MAGIC = 0x5450_4946
VERSION = 1
FLAG_END = 1 << 0
FLAG_REALTIME = 1 << 1
FLAG_DIVERGED = 1 << 2
FLAG_ABORTED = 1 << 3
FLAG_INTERRUPTED = 1 << 4
# The stream's quality of service, as `host-sim/src/telemetry/mod.rs` (`open_service`) builds it:
# a viewer that creates the service (`--create`) must ask for exactly these, or the plant's
# `open_or_create` refuses it.
QOS_MAX_SUBSCRIBERS = 8
QOS_MAX_NODES = QOS_MAX_SUBSCRIBERS + 4
QOS_HISTORY = 64
QOS_MAX_BUFFER = 1024
QOS_MAX_BORROWED = 2
MODES = {0: "lqg", 1: "decentralized", 2: "coordinated", 3: "integral"}


class LiveCounters(ctypes.Structure):
    """The link's counters (`LiveCounters`)."""

    _fields_ = [
        (name, ctypes.c_uint64)
        for name in (
            "exchanged",
            "misses",
            "overruns",
            "misses_on_overrun",
            "absent_periods",
            "late_commands",
            "foreign_frames",
            "reconnects",
            "refused",
            "resends",
            "nacks",
            "bad_frames",
        )
    ]


class LiveRecord(ctypes.Structure):
    """One published period (`LiveRecord`, 352 bytes)."""

    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("version", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("k", ctypes.c_uint64),
        ("periods", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("every", ctypes.c_uint32),
        ("t_s", ctypes.c_double),
        ("x_m", ctypes.c_double),
        ("theta_rad", ctypes.c_double),
        ("xdot_m_s", ctypes.c_double),
        ("thetadot_rad_s", ctypes.c_double),
        ("tip_w_m", ctypes.c_double),
        ("q", ctypes.c_double * 4),
        ("y1_m", ctypes.c_double),
        ("y2_rad", ctypes.c_double),
        ("y3_m_s2", ctypes.c_double),
        ("u1_v", ctypes.c_double),
        ("u2_n", ctypes.c_double),
        ("energy_j", ctypes.c_double),
        ("x_ref_m", ctypes.c_double),
        ("theta_ref_rad", ctypes.c_double),
        ("y3_ref_m_s2", ctypes.c_double),
        ("u_ad1", ctypes.c_double),
        ("u_ad2", ctypes.c_double),
        ("norm_m", ctypes.c_double),
        ("norm_n", ctypes.c_double),
        ("counters", LiveCounters),
        ("faults", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("n_modes", ctypes.c_uint32),
        ("mode", ctypes.c_uint32),
        ("link", ctypes.c_char * 16),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the Rust side declares."""
        return TYPE_NAME


assert ctypes.sizeof(LiveRecord) == 352, ctypes.sizeof(LiveRecord)

# What is plotted: (column, value of a record).
SERIES = {
    "t": lambda r: r.t_s,
    "x": lambda r: r.x_m,
    "x_ref": lambda r: r.x_ref_m,
    "theta": lambda r: r.theta_rad,
    "theta_ref": lambda r: r.theta_ref_rad,
    "y3": lambda r: r.y3_m_s2,
    "u1": lambda r: r.u1_v,
    "u2": lambda r: r.u2_n,
    "u_ad1": lambda r: r.u_ad1,
    "u_ad2": lambda r: r.u_ad2,
    "norm_m": lambda r: r.norm_m,
    "norm_n": lambda r: r.norm_n,
    "q1": lambda r: r.q[0],
    "misses": lambda r: r.counters.misses,
    "overruns": lambda r: r.counters.overruns,
}


class Stream:
    """A subscriber of one telemetry service, counting lost records."""

    def __init__(self, service: str, prefix: str, wait_s: float, buffer: int, create: bool):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Fatal)
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(prefix)
        self.node = (
            iox2.NodeBuilder.new()
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        until = time.monotonic() + wait_s
        name = iox2.ServiceName.new(service)
        while True:
            try:
                builder = self.node.service_builder(name).publish_subscribe(LiveRecord)
                if create:
                    self.service = (
                        builder.max_publishers(1)
                        .max_subscribers(QOS_MAX_SUBSCRIBERS)
                        .max_nodes(QOS_MAX_NODES)
                        .history_size(QOS_HISTORY)
                        .subscriber_max_buffer_size(QOS_MAX_BUFFER)
                        .subscriber_max_borrowed_samples(QOS_MAX_BORROWED)
                        .enable_safe_overflow(True)
                        .open_or_create()
                    )
                else:
                    self.service = builder.open()
                break
            except iox2.PublishSubscribeOpenError as e:
                if "DoesNotExist" not in repr(e) or time.monotonic() > until:
                    raise SystemExit(
                        f"watch_plot: no telemetry service {service!r} (prefix {prefix!r}) "
                        f"within {wait_s} s ({e!r}): is a run going? `host-sim hil` publishes "
                        "on NAME/telemetry"
                    )
                time.sleep(0.05)
        self.subscriber = self.service.subscriber_builder().buffer_size(buffer).create()
        # A line a script can wait on: from here on, no record of the run is missed.
        print(f"watch_plot: subscribed to {service}", file=sys.stderr, flush=True)
        self.next_seq = None
        self.received = 0
        self.lost = 0
        self.end = None
        self.last = None
        self.seen_publisher = False

    def drain(self):
        """Every record waiting now, as copies."""
        out = []
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return out
            r = LiveRecord.from_buffer_copy(sample.payload().contents)
            sample.delete()
            if r.magic != MAGIC or r.version != VERSION:
                continue
            if self.next_seq is not None and r.seq > self.next_seq:
                self.lost += r.seq - self.next_seq
            self.next_seq = r.seq + 1
            self.received += 1
            self.last = r
            if r.flags & FLAG_END:
                self.end = r
            else:
                out.append(r)

    def publisher_gone(self) -> bool:
        """The publisher left (after it had been there) without an end record."""
        n = self.service.dynamic_config.number_of_publishers
        if n > 0:
            self.seen_publisher = True
            return False
        return self.seen_publisher or self.received > 0


def verdict(r) -> str:
    if r.flags & FLAG_DIVERGED:
        return "diverged"
    if r.flags & FLAG_ABORTED:
        return "aborted"
    if r.flags & FLAG_INTERRUPTED:
        return "interrupted"
    return "completed"


def make_figure(plt):
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    return fig, axes


def draw(fig, axes, data, stream, service):
    t = data["t"]
    for ax in axes:
        ax.clear()
        ax.grid(True, alpha=0.3)
    a = axes[0]
    a.plot(t, data["theta"], label="theta")
    a.plot(t, data["theta_ref"], "--", label="theta_m (reference)")
    a.set_ylabel("rad")
    a.legend(loc="upper right", fontsize=8)
    a = axes[1]
    a.plot(t, data["x"], label="x")
    a.plot(t, data["x_ref"], "--", label="x_m (reference)")
    a.set_ylabel("m")
    a.legend(loc="upper right", fontsize=8)
    a = axes[2]
    a.plot(t, data["y3"], label="y3 (tip acceleration)", color="tab:red")
    a.set_ylabel("m/s^2")
    a.legend(loc="upper right", fontsize=8)
    a = axes[3]
    a.plot(t, data["u1"], label="u1 (V)")
    a.plot(t, [10 * v for v in data["u2"]], label="10 u2 (N)")
    a.plot(t, data["u_ad1"], label="u_ad1 (V)")
    a.set_ylabel("inputs")
    a.legend(loc="upper right", fontsize=8)
    a = axes[4]
    a.plot(t, data["norm_m"], label="||M||")
    a.plot(t, data["norm_n"], label="||N||")
    a.set_ylabel("weight norms")
    a.set_xlabel("t (s)")
    a.legend(loc="upper center", fontsize=8)
    a2 = a.twinx()
    a2.plot(t, data["misses"], ":", color="tab:gray", label="controller misses")
    a2.plot(t, data["overruns"], ":", color="tab:brown", label="plant overruns")
    a2.set_ylabel("count")
    a2.legend(loc="upper right", fontsize=8)
    last = stream.end or stream.last
    head = f"{service}"
    if last is not None:
        c = last.counters
        head += (
            f" | {last.link.decode(errors='replace')}, {MODES.get(last.mode, '?')}, "
            f"{'realtime' if last.flags & FLAG_REALTIME else 'as fast as the link'}"
            f" | t {last.t_s:.2f} s | {stream.received} records, {stream.lost} lost"
            f"\nlink: {c.exchanged} periods, {c.misses} controller misses, {c.overruns} plant "
            f"overruns ({c.misses_on_overrun} missed on them), {c.late_commands} late, "
            f"{c.absent_periods} without a controller"
        )
        if stream.end is not None:
            head += f" | run ended: {verdict(stream.end)}"
    fig.suptitle(head, fontsize=9)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("service", nargs="?", default="fip/hil/telemetry")
    p.add_argument("--iox-prefix", default="iox2_", help="the run's --iox-prefix")
    p.add_argument("--wait-s", type=float, default=10.0, help="wait for the service")
    p.add_argument("--buffer", type=int, default=64, help="queue length (records)")
    p.add_argument("--seconds", type=float, default=None, help="stop after S s")
    p.add_argument("--save", default=None, help="write the figure to PNG (no window)")
    p.add_argument("--window-s", type=float, default=None, help="plot the last S s only")
    p.add_argument(
        "--create",
        action="store_true",
        help="create the service if no run has yet (the plant's QoS), so that this viewer, "
        "started before the run, sees its every record",
    )
    args = p.parse_args()

    import matplotlib

    if args.save:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stream = Stream(args.service, args.iox_prefix, args.wait_s, args.buffer, args.create)
    data = {k: [] for k in SERIES}
    fig, axes = make_figure(plt)
    if not args.save:
        plt.ion()
        plt.show(block=False)
    start = time.monotonic()
    last_draw = 0.0
    why = ""
    try:
        while True:
            for r in stream.drain():
                for k, f in SERIES.items():
                    data[k].append(f(r))
            if args.window_s is not None and data["t"]:
                t_min = data["t"][-1] - args.window_s
                while data["t"] and data["t"][0] < t_min:
                    for v in data.values():
                        v.pop(0)
            if stream.end is not None:
                why = f"the run ended ({verdict(stream.end)})"
                break
            if stream.publisher_gone():
                stream.drain()
                why = "the publisher vanished without an end record"
                break
            if args.seconds is not None and time.monotonic() - start > args.seconds:
                why = f"{args.seconds} s elapsed"
                break
            now = time.monotonic()
            if not args.save and now - last_draw > 0.2:
                draw(fig, axes, data, stream, args.service)
                fig.canvas.draw_idle()
                plt.pause(0.001)
                last_draw = now
            time.sleep(0.01)
    except KeyboardInterrupt:
        why = "interrupted"
    draw(fig, axes, data, stream, args.service)
    print(
        f"watch_plot: {stream.received} records received, {stream.lost} lost; {why}",
        file=sys.stderr,
    )
    if args.save:
        fig.tight_layout()
        fig.savefig(args.save, dpi=90)
        print(f"watch_plot: wrote {args.save}", file=sys.stderr)
    elif why != "interrupted":
        plt.ioff()
        plt.show()
    return 0


if __name__ == "__main__":
    sys.exit(main())
