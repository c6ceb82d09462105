"""The rigid-model LQG and its reference model as docs/protocol.md ("The controllers'
equations") writes them down, i.e. as `fip_firmware::Controller` runs them in mode `lqg`:

- start (first sample): x_hat(0|-1) = [y1, y2, 0, 0], reference model x_m(0) = [y1, y2, 0, 0];
- per sample: innovation nu = [y1, y2] - x_hat[0:2]; x_hat(k|k) = x_hat + L nu;
  u_c1 = -K x_hat(k|k); x_hat(k+1|k) = Acl x_hat(k|k);
- reference model: u_m1 = -K x_m; y_m3 = d3 u_m1(k-1) + c3 x_m; x_m <- Acl x_m;
- u1 = clamp(u_c1, +-u1_max); u2 = 0; anti-windup: x_hat(k+1|k) += Bd[:, 0] (u1 - u_c1);
- a sample gap of g periods (realtime losses): g coasting steps x_hat <- Ad x_hat + Bd1 u1_held
  (and the reference model runs on), after more than 25 (the hold limit) a restart.

Arithmetic (`arith`): "float64" (numpy, the default), "float32" (numpy f32, numpy's own
summation order), or "exact" (f32, every matrix-vector product summed column by column as
nalgebra's gemv does, each product and sum rounded to f32, no fused multiply-add: the same
operations as the firmware on the host, so the commands are bit-identical). The coefficients are
the firmware's f32 values in every case.
"""

import math

import numpy as np

from . import wire
from .wire import ActuatorCommand

HOLD_LIMIT = 25
# The input guard's ranges (docs/protocol.md, "Refused samples").
Y_MAX = (1.0, 1.6, 5000.0)


def _gemv_f32(a, x, init=None):
    """a x in f32 as nalgebra's gemv sums it: y = a[:, 0] x0, then y += a[:, j] xj for j = 1..
    (with `init`: y = init, then y += a[:, j] xj from j = 0), each step rounded to f32."""
    y = a[:, 0] * x[0] if init is None else init + a[:, 0] * x[0]
    for j in range(1, a.shape[1]):
        y = y + a[:, j] * x[j]
    return y


def _m(value, dtype):
    return np.asarray(value, dtype=np.float32).astype(dtype)


class Lqg:
    """Controller mode `lqg`, origin external, the design's coefficient hash."""

    name = "py-lqg"
    mode = "lqg"

    def __init__(self, coeffs, u1_max_v=1000.0, u2_max_n=1000.0, arith="float64"):
        dtype = np.float64 if arith == "float64" else np.float32
        self.dtype = dtype
        if arith == "exact":
            self.mv = _gemv_f32
            self.dot = lambda row, x, init=None: _gemv_f32(
                row[None, :], x, None if init is None else np.array([init], np.float32)
            )[0]
        else:
            self.mv = lambda a, x: a @ x
            self.dot = lambda row, x, init=None: (row @ x) if init is None else init + row @ x
        self.period_us = coeffs["period_us"]
        lqg, ref, obs = coeffs["lqg"], coeffs["reference"], coeffs["observer"]
        self.k = _m(lqg["k"], dtype)[0]
        self.l = _m(lqg["l"], dtype)
        self.acl = _m(lqg["acl"], dtype)
        self.r_acl = _m(ref["acl"], dtype)
        self.r_k = _m(ref["k"], dtype)[0]
        self.c3 = _m(ref["c3"], dtype)[0]
        self.d3 = dtype(np.float32(ref["d3_u1"]))
        self.ad = _m(obs["ad"], dtype)
        self.bd1 = _m(obs["bd"], dtype)[:, 0].copy()
        self.u1_max = dtype(np.float32(u1_max_v))
        self.u2_max_n = u2_max_n
        self.u1_max_v = u1_max_v
        self.reset()

    def reset(self):
        self.started = False
        self.z = np.zeros(4, self.dtype)
        self.xm = np.zeros(4, self.dtype)
        self.um_prev = self.dtype(0)
        self.last = ActuatorCommand()
        self.last_seq = None
        self.last_r = 0.0
        self.faults = wire.FaultCounters()

    def _about(self, x, r):
        """x - x_r, x_r = [r, 0, 0, 0]: the regulator works about the cart set-point r."""
        e = x.copy()
        e[0] = e[0] - r
        return e

    def _back(self, e, r):
        """e + x_r; nothing added at r = 0 (keeps the regulation run's bits, as the firmware)."""
        if r != 0:
            e = e.copy()
            e[0] = e[0] + r
        return e

    def _reference(self, r):
        x = self.xm
        e = self._about(x, r)
        um = -self.dot(self.r_k, e)
        y3 = self.dot(self.c3, e, self.d3 * self.um_prev)
        self.xm = self._back(self.mv(self.r_acl, e), r)
        self.um_prev = um
        return x, y3

    def _hold(self, sample):
        cmd = ActuatorCommand.from_buffer_copy(bytes(self.last))
        if not self.started:
            cmd.u1_v = 0.0
            cmd.u2_n = 0.0
        cmd.seq = sample.seq
        cmd.t_us = sample.t_us
        cmd.status = wire.STATUS_SAFE_HOLD
        cmd.telemetry.faults = self.faults
        return cmd

    def step(self, sample) -> ActuatorCommand:
        y = (sample.y1_m, sample.y2_rad, sample.y3_m_s2)
        # The set-point is checked with the measurements (finite, within the y1 range).
        checked = y + (sample.cart_setpoint_m,)
        if not all(math.isfinite(v) for v in checked):
            self.faults.non_finite += 1
            return self._hold(sample)
        if any(abs(v) > m for v, m in zip(checked, Y_MAX + (Y_MAX[0],))):
            self.faults.out_of_range += 1
            return self._hold(sample)
        if self.last_seq is not None:
            gap = ((sample.seq - self.last_seq + 2**31) % 2**32) - 2**31 - 1
            if gap > HOLD_LIMIT:
                self.started = False
            elif self.started:
                for _ in range(max(gap, 0)):
                    self.z = self.mv(self.ad, self.z) + self.bd1 * self.dtype(self.last.u1_v)
                    self._reference(self.dtype(self.last_r))
        self.last_seq = sample.seq
        dt = self.dtype
        y1, y2 = dt(np.float32(y[0])), dt(np.float32(y[1]))
        if not self.started:
            self.z = np.array([y1, y2, 0, 0], dt)
            self.xm = np.array([y1, y2, 0, 0], dt)
            self.um_prev = dt(0)
            self.started = True
        z = self.z
        xh = z + self.mv(self.l, np.array([y1 - z[0], y2 - z[1]], dt))
        r = dt(np.float32(sample.cart_setpoint_m))
        e = self._about(xh, r)
        u_c1 = -self.dot(self.k, e)
        self.z = self._back(self.mv(self.acl, e), r)
        xm, y3m = self._reference(r)
        self.last_r = r
        u1 = min(max(u_c1, -self.u1_max), self.u1_max)
        status = wire.STATUS_SATURATED if u1 != u_c1 else 0
        self.z = self.z + self.bd1 * (u1 - u_c1)
        cmd = ActuatorCommand()
        cmd.seq = sample.seq
        cmd.status = status
        cmd.t_us = sample.t_us
        cmd.u1_v = float(u1)
        cmd.u2_n = 0.0
        t = cmd.telemetry
        t.x_ref_m = float(xm[0])
        t.theta_ref_rad = float(xm[1])
        t.y3_ref_m_s2 = float(y3m)
        t.faults = self.faults
        self.last = cmd
        return cmd
