"""A controller behind the HIL rig's iceoryx2 services, in Python.

The same rules as the Rust node (host-sim/src/hil/controller_node.rs), written down in
docs/protocol.md: answer the plant's hello (only for the session this process was started for,
and only if the plant asks for this controller), then check every sample frame (checksum,
session, sequence number) and answer it with the command carrying the same number.
"""

import ctypes
import os
import signal
import sys
import time

import iceoryx2 as iox

from . import wire
from .wire import CommandFrame, FrameHeader, SampleFrame, WireSpec

# The services' QoS: exactly the Rust side's (host-sim/src/hil/services.rs), so that whoever
# comes first creates the services and the other one opens them.
QUEUE_DEPTH = 8
MAX_NODES = 8


class Spec:
    """What this controller answers a hello with (WireSpec)."""

    def __init__(self, mode, u1_max_v, u2_max_n, coefficients_hash, origin, session=None):
        self.mode = mode
        self.u1_max_v = u1_max_v
        self.u2_max_n = u2_max_n
        self.coefficients_hash = coefficients_hash
        self.origin = origin
        self.session = session

    def wire(self) -> WireSpec:
        s = WireSpec()
        s.bound_session = self.session or 0
        s.coefficients_hash = self.coefficients_hash
        s.mode = wire.MODES[self.mode]
        s.u1_max_v_bits = wire.f32_bits(self.u1_max_v)
        s.u2_max_n_bits = wire.f32_bits(self.u2_max_n)
        s.origin = self.origin
        return s

    def mismatch(self, wanted: WireSpec):
        """What differs from the controller the plant asks for (None: it matches)."""
        mine = self.wire()
        diffs = []
        if wanted.mode != mine.mode:
            diffs.append(f"mode #{wanted.mode} asked, this is {self.mode}")
        if wanted.u1_max_v_bits != mine.u1_max_v_bits:
            diffs.append(f"|u1| <= {wire.bits_f32(wanted.u1_max_v_bits)} V asked, this has {self.u1_max_v}")
        if wanted.u2_max_n_bits != mine.u2_max_n_bits:
            diffs.append(f"|u2| <= {wire.bits_f32(wanted.u2_max_n_bits)} N asked, this has {self.u2_max_n}")
        if wanted.origin != mine.origin:
            diffs.append(
                "the plant asks for the firmware controller (run it with `hil --attach --external`)"
                if wanted.origin == wire.ORIGIN_FIRMWARE
                else f"origin {wanted.origin} asked"
            )
        own_law = mine.origin == wire.ORIGIN_EXTERNAL and mine.coefficients_hash == 0
        if wanted.coefficients_hash != mine.coefficients_hash and not own_law:
            diffs.append(
                f"coefficients {wanted.coefficients_hash:016x} asked, "
                f"this runs {mine.coefficients_hash:016x}"
            )
        return ", ".join(diffs) or None


class Rig:
    """The controller's seat on rig `service`: sample subscriber, command publisher, events."""

    def __init__(self, service: str, iox_prefix: str, node_name: str):
        iox.set_log_level_from_env_or(iox.LogLevel.Fatal)
        config = iox.config.default()
        config.global_cfg.prefix = iox.FileName.new(iox_prefix)
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(node_name))
            .config(config)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )

        def pub_sub(leaf, t):
            return (
                self.node.service_builder(iox.ServiceName.new(f"{service}/{leaf}"))
                .publish_subscribe(t)
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(MAX_NODES)
                .history_size(0)
                .subscriber_max_buffer_size(QUEUE_DEPTH)
                .enable_safe_overflow(True)
                .open_or_create()
            )

        def event(leaf):
            return (
                self.node.service_builder(iox.ServiceName.new(f"{service}/{leaf}"))
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .max_nodes(MAX_NODES)
                .open_or_create()
            )

        self.sample_service = pub_sub("sample", SampleFrame)
        self.command_service = pub_sub("command", CommandFrame)
        self.sample_ready = event("sample_ready")
        self.command_ready = event("command_ready")
        self.subscriber = self.sample_service.subscriber_builder().create()
        self.publisher = self.command_service.publisher_builder().max_loaned_samples(2).create()
        self.notifier = self.command_ready.notifier_builder().create()
        self.listener = self.sample_ready.listener_builder().create()
        self.pid = os.getpid()

    def receive(self):
        """The next sample frame (a copy), or None."""
        s = self.subscriber.receive()
        if s is None:
            return None
        frame = SampleFrame()
        ctypes.memmove(ctypes.byref(frame), s.payload_ptr, ctypes.sizeof(frame))
        s.delete()
        return frame

    def wait(self, timeout_s: float):
        """Sleeps on the plant's `sample_ready` event, at most `timeout_s`."""
        try:
            self.listener.timed_wait(iox.Duration.from_secs_f64(timeout_s))
        except iox.ListenerWaitError:
            pass  # a signal cut the wait short: the caller looks at it

    def send(self, frame: CommandFrame, wake: bool):
        wire.seal(frame)
        self.publisher.send_copy(frame)
        if wake:
            self.notifier.notify()

    def plant_alive(self) -> bool:
        """Whether another live node (the plant) has the rig's sample service open."""
        me = self.node.id
        for state in self.sample_service.nodes:
            if isinstance(state, iox.NodeState.Alive) and state[0].id != me:
                return True
        return False

    def close(self):
        for port in (self.listener, self.notifier, self.publisher, self.subscriber):
            port.delete()


def _answer_frame(h: FrameHeader, pid: int, flags: int) -> CommandFrame:
    out = CommandFrame()
    out.header.session = h.session
    out.header.seq = h.seq
    out.header.flags = flags
    out.header.pid = pid
    return out


class Stats:
    def __init__(self):
        self.answered = 0
        self.refused = 0
        self.lost = 0
        self.sessions = 0
        self.hellos_refused = 0
        self.step_s_max = 0.0
        self.step_s_sum = 0.0


def serve(controller, spec: Spec, rig: Rig, once=True, idle_exit_s=None, log=sys.stderr):
    """Serves plant sessions with `controller` (reset(), step(sample) -> ActuatorCommand) until
    the first session ends (`once`), the plant leaves, or SIGINT/SIGTERM. Returns (why, Stats)."""
    stats = Stats()
    stop = {"sig": None}

    def on_signal(sig, _frame):
        stop["sig"] = sig

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None  # {"id", "next_seq"}
    refused_sessions = set()
    my_spec = spec.wire()
    wake = True
    last_frame = time.monotonic()
    last_liveness = time.monotonic()

    def reject(h, why):
        stats.refused += 1
        if why != wire.REASON_NO_HELLO or h.session not in refused_sessions:
            print(f"{spec_name}: refused sample {h.seq}: {wire.REASONS[why]}", file=log)
        out = _answer_frame(h, rig.pid, wire.FLAG_REJECT)
        out.header.reason = why
        out.command.seq = h.seq
        out.command.status = wire.STATUS_SAFE_HOLD
        rig.send(out, wake)

    spec_name = controller.name
    try:
        while True:
            if stop["sig"] is not None:
                return f"signal {stop['sig']}", stats
            frame = rig.receive()
            if frame is None:
                now = time.monotonic()
                if now - last_liveness > 0.05:
                    last_liveness = now
                    if session is not None and not rig.plant_alive():
                        return "the plant left", stats
                if idle_exit_s is not None and now - last_frame > idle_exit_s:
                    return f"no sample for {idle_exit_s} s", stats
                if wake or session is None:
                    rig.wait(0.001)
                continue
            last_frame = time.monotonic()
            h = frame.header
            if not wire.verify(frame):
                reject(h, wire.REASON_CORRUPT)
                continue
            wake = bool(h.flags & wire.FLAG_WAKE_EVENT)
            wake_flag = h.flags & wire.FLAG_WAKE_EVENT
            if h.flags & wire.FLAG_HELLO:
                if h.flags & wire.FLAG_REFUSED:
                    why = wire.REASONS.get(h.reason, "unknown reason")
                    return f"refused by the plant (pid {h.pid}): {why}", stats
                if spec.session is not None and h.session != spec.session:
                    code, detail = wire.REASON_WRONG_SESSION, (
                        f"started for session {spec.session:016x}, the plant is {h.session:016x}"
                    )
                else:
                    detail = spec.mismatch(frame.spec)
                    code = wire.REASON_SPEC_MISMATCH if detail else None
                out = _answer_frame(h, rig.pid, wire.FLAG_HELLO | wake_flag)
                out.spec = my_spec
                if code is not None:
                    out.header.flags |= wire.FLAG_REJECT
                    out.header.reason = code
                    if h.session not in refused_sessions:
                        refused_sessions.add(h.session)
                        stats.hellos_refused += 1
                        print(f"{spec_name}: refused the hello of plant pid {h.pid}: {detail}", file=log)
                    if session is not None and session["id"] == h.session:
                        session = None
                else:
                    if session is None or session["id"] != h.session:
                        controller.reset()
                        stats.sessions += 1
                        print(
                            f"{spec_name}: pid {rig.pid} accepted the hello of plant pid {h.pid}, "
                            f"session {h.session:016x}",
                            file=log,
                        )
                    session = {"id": h.session, "next_seq": None}
                rig.send(out, wake)
                continue
            if h.flags & wire.FLAG_END:
                if session is not None and session["id"] == h.session:
                    if once:
                        return "session ended", stats
                    session = None
                continue
            if session is None or session["id"] != h.session:
                reject(h, wire.REASON_NO_HELLO)
                refused_sessions.add(h.session)
                continue
            nxt = session["next_seq"]
            if nxt is not None and not h.flags & wire.FLAG_RESYNC:
                ahead = ((h.seq - nxt + 2**31) % 2**32) - 2**31
                if ahead > 0 and h.flags & wire.FLAG_REALTIME:
                    stats.lost += ahead
                elif ahead != 0 or frame.sample.seq != h.seq:
                    reject(h, wire.REASON_OUT_OF_ORDER if ahead > 0 else wire.REASON_DUPLICATE)
                    continue
            t0 = time.perf_counter()
            cmd = controller.step(frame.sample)
            dt = time.perf_counter() - t0
            stats.step_s_max = max(stats.step_s_max, dt)
            stats.step_s_sum += dt
            out = _answer_frame(h, rig.pid, wake_flag)
            out.command = cmd
            rig.send(out, wake)
            stats.answered += 1
            session["next_seq"] = (h.seq + 1) % 2**32
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
