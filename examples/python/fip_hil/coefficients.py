"""The firmware's coefficients as `host-sim design --json` prints them (`firmware_coefficients`),
and the coefficient hash of the HIL handshake, computed from them (docs/protocol.md)."""

import hashlib
import json
import os
import shutil
import struct
import subprocess

import numpy as np

# The hash's order: (block, field) as fip_firmware::Coefficients declares them.
HASH_ORDER = [
    ("lqg", "k"), ("lqg", "l"), ("lqg", "acl"),
    ("reference", "acl"), ("reference", "k"), ("reference", "c3"), ("reference", "d3_u1"),
    ("accel", "a"), ("accel", "b"), ("accel", "ka"),
    ("observer", "ad"), ("observer", "bd"), ("observer", "l"), ("observer", "training_t"),
    ("adaptation", "gamma_m"), ("adaptation", "gamma_n"), ("adaptation", "sigma_k"),
    ("adaptation", "dt_s"), ("adaptation", "m_max"), ("adaptation", "n_max"),
    ("integral", "gain"), ("integral", "leak"), ("integral", "dt_s"), ("integral", "u_max"),
]


def find_host_sim():
    """`host-sim` on PATH, else this repository's release or debug build, else `cargo run`."""
    found = shutil.which("host-sim")
    if found:
        return [found]
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..")
    for profile in ("release", "debug"):
        exe = os.path.join(root, "target", profile, "host-sim")
        if os.access(exe, os.X_OK):
            return [os.path.normpath(exe)]
    return ["cargo", "run", "-q", "--manifest-path", os.path.join(root, "Cargo.toml"),
            "-p", "fip-host-sim", "--"]


def load(path=None, host_sim=None, params=None):
    """`firmware_coefficients` of a `host-sim design --json` output file, or of running it."""
    if path:
        with open(path) as f:
            design = json.load(f)
    else:
        exe = [host_sim] if host_sim else find_host_sim()
        cmd = exe + ["design", "--json"] + (["--params", params] if params else [])
        design = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    return design["firmware_coefficients"]


def f32_values(value):
    """The f32 values of a scalar or a matrix given as rows, in column-major order."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = a.reshape(1)
    f = a.astype(np.float32)
    if not np.array_equal(f.astype(np.float64), a):
        raise ValueError("a coefficient is not an f32 value")
    return f.flatten(order="F") if f.ndim == 2 else f


def sha256(c) -> bytes:
    """SHA-256 over the coefficients' bits in the documented order."""
    h = hashlib.sha256()
    h.update(struct.pack("<f", c["period_s"]))
    h.update(struct.pack("<Q", c["period_us"]))
    for block, field in HASH_ORDER:
        h.update(f32_values(c[block][field]).astype("<f4").tobytes())
    return h.digest()


def handshake_hash(c) -> int:
    """The handshake's 64-bit hash: the first 8 bytes of `sha256`, big-endian. Raises if it does
    not reproduce the `sha256` host-sim printed (the values were not read as the firmware's)."""
    digest = sha256(c)
    if digest.hex() != c["sha256"]:
        raise ValueError(f"coefficient hash {digest.hex()} != host-sim's {c['sha256']}")
    return int.from_bytes(digest[:8], "big")
