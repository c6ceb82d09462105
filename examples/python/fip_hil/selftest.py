"""python -m fip_hil.selftest [docs/protocol.md]: these ctypes structures against the protocol
document (every layout table: field, offset, type, size; size, alignment and type name of each
type) and the document's worked checksum example against `wire.checksum`."""

import ctypes
import os
import re
import sys

from . import wire

TYPES = {t.__name__: t for t in (
    wire.SampleFrame, wire.CommandFrame, wire.FrameHeader, wire.WireSpec, wire.SensorSample,
    wire.ActuatorCommand, wire.Telemetry, wire.FaultCounters)}
SCALARS = {ctypes.c_uint32: "u32", ctypes.c_uint64: "u64", ctypes.c_float: "f32"}


def layouts(doc):
    out, cur = {}, None
    for line in doc.splitlines():
        m = re.match(r"### `(\w+)`: `([^`]+)`, (\d+) bytes, alignment (\d+)", line)
        if m:
            cur = out[m[1]] = {"type_name": m[2], "size": int(m[3]), "align": int(m[4]), "fields": []}
        elif line.startswith("## "):
            cur = None
        elif cur is not None and line.startswith("|"):
            c = [x.strip() for x in line.strip().strip("|").split("|")]
            if c[0].isdigit():
                cur["fields"].append((c[1], int(c[0]), c[2], int(c[3])))
    return out


def main(path=None):
    path = path or os.path.join(os.path.dirname(__file__), "..", "..", "..", "docs", "protocol.md")
    doc = open(path).read()
    errors = []
    found = layouts(doc)
    if sorted(found) != sorted(TYPES):
        errors.append(f"layout sections {sorted(found)} != {sorted(TYPES)}")
    for name, d in found.items():
        t = TYPES.get(name)
        if t is None:
            continue
        mine = [(f, getattr(t, f).offset, SCALARS.get(ft, ft.__name__), getattr(t, f).size)
                for f, ft in t._fields_]
        for what, a, b in (("size", ctypes.sizeof(t), d["size"]), ("alignment", ctypes.alignment(t), d["align"]),
                           ("type name", t.type_name(), d["type_name"]), ("fields", mine, d["fields"])):
            if a != b:
                errors.append(f"{name} {what}: python {a} != document {b}")
    block = doc.split("<!-- checksum-example -->")[1].split("```")
    data = bytes(int(b, 16) for b in block[1].split())
    documented = int(re.search(r"checksum = `0x([0-9a-f]+)`", block[2])[1], 16)
    frame = wire.SampleFrame.from_buffer_copy(data)
    if not wire.verify(frame) or frame.header.checksum != documented:
        errors.append(f"checksum example: {frame.header.checksum:#x} documented {documented:#x}")
    for e in errors:
        print("error:", e, file=sys.stderr)
    print(f"selftest: {len(found)} layouts and the checksum example against {os.path.normpath(path)}: "
          + ("ok" if not errors else f"{len(errors)} error(s)"))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
