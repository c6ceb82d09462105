#!/usr/bin/env bash
# The Python controllers in the loop (called by .ci/test): a venv with iceoryx2 0.10.0 and numpy
# (target/py-venv, made once and reused), then 10 s lockstep HIL runs of the rigid plant from a
# 10 degree tilt, seed 1, with the Rust node and with examples/python's LQG, compared:
#   - Python LQG in float64 and float32 (numpy): bounded, rms x / theta errors and rms y3 within
#     1e-4 relative of the Rust run's with ideal encoders; on the nominal plant (quantised
#     encoders) printed;
#   - Python LQG in the firmware's f32 order (--arith exact): run.csv identical to the Rust run's;
#   - the handshake: an external controller is refused unless the plant says --external (and the
#     firmware's node when it does), a controller of another session is refused; summary.json
#     names who answered (pid, node).
#   - the ctypes frames against docs/protocol.md's tables (python -m fip_hil.selftest).
# Exits non-zero on any failed check.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
VENV=${FIP_PY_VENV:-$ROOT/target/py-venv}
OUT=$ROOT/target/py-check
PY=$VENV/bin/python

if ! "$PY" -c 'import iceoryx2, numpy' 2>/dev/null; then
    echo "creating $VENV (iceoryx2==0.10.0, numpy)"
    rm -rf "$VENV"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q iceoryx2==0.10.0 numpy
fi
# matplotlib for the live plot (examples/python/watch_plot.py), added to an older venv too.
"$PY" -c 'import matplotlib' 2>/dev/null || "$VENV/bin/pip" install -q matplotlib
"$PY" -c 'import iceoryx2, numpy, matplotlib, sys; print("python", sys.version.split()[0], "numpy", numpy.__version__, "matplotlib", matplotlib.__version__)'

cargo build -q -p fip-host-sim --bin host-sim
HS=$ROOT/target/debug/host-sim
rm -rf "$OUT" && mkdir -p "$OUT"
"$HS" design --json >"$OUT/design.json"
printf '[sensors]\nquantize = false\n' >"$OUT/ideal-encoders.toml"

PREFIX="fippy$$_"
export PYTHONPATH=$ROOT/examples/python
pids=()
# At the end every process of this check is gone: what is left under its private iceoryx2 prefix
# (the domain's small management segment, which the Rust side's DomainGuard removes when it is
# the last node out, the Python binding does not) goes too.
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    rm -f /dev/shm/"$PREFIX"* /tmp/iceoryx2/"$PREFIX"*
}
trap cleanup EXIT
token() { "$PY" -c 'import secrets; print("%016x" % (secrets.randbits(64) | 1))'; }
COMMON=(--controller lqg --plant rigid --duration 10 --seed 1 --iox-prefix "$PREFIX")

# The Rust node (started by the plant).
rust() { # NAME [hil args...]
    local name=$1
    shift
    "$HS" hil "${COMMON[@]}" --service "fippy/$name" --out "$OUT/$name" "$@" 2>&1 | grep -E '^lqg on' | sed "s/^/[$name] /"
}
# A Python controller started first, then the plant attaching: PY_ARGS, then -- and hil args.
python_run() { # NAME PYFIRST(1|0) [python args...] -- [hil args...]
    local name=$1 first=$2
    shift 2
    local pyargs=()
    while [ "$1" != -- ]; do pyargs+=("$1"); shift; done
    shift
    local session
    session=$(token)
    local svc="fippy/$name"
    if [ "$first" = 0 ]; then
        "$HS" hil "${COMMON[@]}" --attach --session "$session" --service "$svc" --out "$OUT/$name" "$@" \
            >"$OUT/$name.plant.log" 2>&1 &
        local plant=$!
        sleep 0.5
    fi
    "$PY" -m fip_hil --service "$svc" --iox-prefix "$PREFIX" --session "$session" \
        --design "$OUT/design.json" --idle-exit-s 20 "${pyargs[@]}" >"$OUT/$name.py.log" 2>&1 &
    local py=$!
    pids+=("$py")
    echo "$py" >"$OUT/$name.pid"
    local rc=0
    if [ "$first" = 1 ]; then
        wait_ready "$OUT/$name.py.log" ": pid $py on" "$py"
        "$HS" hil "${COMMON[@]}" --attach --session "$session" --service "$svc" --out "$OUT/$name" "$@" \
            >"$OUT/$name.plant.log" 2>&1 || rc=$?
    else
        wait "$plant" || rc=$?
    fi
    # A controller that refused the plant waits for another one: end it when its plant is gone.
    for _ in $(seq 50); do kill -0 "$py" 2>/dev/null || break; sleep 0.1; done
    kill "$py" 2>/dev/null || true
    wait "$py" || true
    grep -E '^lqg on' "$OUT/$name.plant.log" | sed "s/^/[$name] /" || true
    sed "s/^/[$name] /" "$OUT/$name.py.log" | tail -1
    return $rc
}

# Waits until process PID has written a line matching PATTERN to LOG (its ports are open); the
# limit only catches a process that hangs.
wait_ready() {
    local log=$1 pattern=$2 pid=$3
    for _ in $(seq 600); do
        grep -q "$pattern" "$log" 2>/dev/null && return 0
        kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; echo "error: pid $pid ended before it was ready" >&2; exit 1; }
        sleep 0.1
    done
    cat "$log" >&2
    echo "error: pid $pid not ready within 60 s" >&2
    exit 1
}

"$PY" -m fip_hil.selftest "$ROOT/docs/protocol.md"

echo "--- nominal rigid plant (quantised encoders)"
rust rust-nominal --wake event
python_run py-f64-nominal 1 --controller lqg --arith float64 -- --external --wake event
python_run py-exact-nominal 0 --controller lqg --arith exact -- --external
echo "--- a cart set-point step (0.1 m at 1 s): the set-point travels in the sample"
rust rust-setpoint --wake event --setpoint 1:0.1
python_run py-exact-setpoint 0 --controller lqg --arith exact -- --external --setpoint 1:0.1
echo "--- rigid plant with ideal encoders (sensors.quantize = false)"
rust rust-ideal --wake event --params "$OUT/ideal-encoders.toml"
python_run py-f64-ideal 1 --controller lqg --arith float64 -- --external --wake event --params "$OUT/ideal-encoders.toml"
python_run py-f32-ideal 1 --controller lqg --arith float32 -- --external --wake event --params "$OUT/ideal-encoders.toml"
echo "--- the template (its own law, --external)"
python_run py-template 1 --controller template -- --external --wake event

echo "--- the handshake refuses what it must"
if python_run refused-no-external 1 --controller lqg -- --wake event --connect-timeout-s 2; then
    echo "error: the plant accepted an external controller without --external" >&2
    exit 1
fi
grep -q "an external controller" "$OUT/refused-no-external.plant.log" ||
    { echo "error: the refusal does not say why:" >&2; cat "$OUT/refused-no-external.plant.log" >&2; exit 1; }
echo "[refused-no-external] refused: $(grep -o 'an external controller[^;]*' "$OUT/refused-no-external.plant.log" | head -1)"
# A controller bound to another session: never answers this run.
other=$(token)
"$PY" -m fip_hil --service fippy/other --iox-prefix "$PREFIX" --session "$other" \
    --design "$OUT/design.json" --idle-exit-s 5 >"$OUT/other.py.log" 2>&1 &
pids+=("$!")
wait_ready "$OUT/other.py.log" ": pid ${pids[-1]} on" "${pids[-1]}"
if "$HS" hil "${COMMON[@]}" --attach --external --session "$(token)" --service fippy/other \
    --connect-timeout-s 2 --out "$OUT/other" >"$OUT/other.plant.log" 2>&1; then
    echo "error: a controller of another session answered the run" >&2
    exit 1
fi
grep -q "it was started for session" "$OUT/other.plant.log" ||
    { echo "error: the refusal does not name the session:" >&2; cat "$OUT/other.plant.log" >&2; exit 1; }
echo "[other-session] refused: $(grep -o 'it was started for session [^;]*' "$OUT/other.plant.log" | head -1)"

# The firmware's node, asked for an external controller: it refuses, and the plant says why.
"$HS" controller --service fippy/fw --iox-prefix "$PREFIX" --mode lqg --idle-exit-s 5 \
    >"$OUT/fw.node.log" 2>&1 &
pids+=("$!")
wait_ready "$OUT/fw.node.log" "^controller: pid ${pids[-1]} serving" "${pids[-1]}"
if "$HS" hil "${COMMON[@]}" --attach --external --service fippy/fw --connect-timeout-s 2 \
    --out "$OUT/fw" >"$OUT/fw.plant.log" 2>&1; then
    echo "error: the firmware's node answered a run that asked for an external controller" >&2
    exit 1
fi
grep -q "origin firmware (this run needs external)" "$OUT/fw.plant.log" ||
    { echo "error: the refusal does not name the origin:" >&2; cat "$OUT/fw.plant.log" >&2; exit 1; }
echo "[firmware-node] refused: origin firmware (this run needs external)"
kill "${pids[-1]}" 2>/dev/null || true

echo "--- the live stream: the Python plot subscribed to a realtime run of the coordinated controller"
"$PY" examples/python/watch_plot.py fippy/live/telemetry --iox-prefix "$PREFIX" --wait-s 30 \
    --seconds 60 --create --save "$OUT/watch_plot.png" 2>"$OUT/watch_plot.log" &
wp=$!
pids+=("$wp")
# The run starts once the viewer has subscribed (the line it prints).
wait_ready "$OUT/watch_plot.log" '^watch_plot: subscribed' "$wp"
# The deadline verdict is tests/hil_realtime.rs's business, not this check's (shared machine).
"$HS" hil --controller coordinated --mode realtime --duration 4 --seed 1 --max-miss-rate 1 \
    --service fippy/live --iox-prefix "$PREFIX" --out "$OUT/live" >"$OUT/live.plant.log" 2>&1
wait "$wp"
cat "$OUT/watch_plot.log"
"$PY" - "$OUT/live/summary.json" "$OUT/watch_plot.log" "$OUT/watch_plot.png" <<'EOF'
import json, os, re, sys
tel = json.load(open(sys.argv[1]))["telemetry"]
log = open(sys.argv[2]).read()
m = re.search(r"(\d+) records received, (\d+) lost; the run ended", log)
if not m:
    sys.exit("error: watch_plot did not see the run's end record")
got, lost = int(m[1]), int(m[2])
# Subscribed before the run started: it must have every record the plant published.
print(f"live: plant published {tel['published']} of {tel['records']} records, "
      f"watch_plot received {got}, lost {lost}")
if got != tel["records"] or lost or tel["dropped"]:
    sys.exit(f"error: the subscriber missed records: {tel}")
if os.path.getsize(sys.argv[3]) < 10000:
    sys.exit("error: no plot written")
EOF

echo "--- comparison"
"$PY" - "$OUT" <<'EOF'
import json, sys
out = sys.argv[1]
def s(name):
    return json.load(open(f"{out}/{name}/summary.json"))
keys = [("rms_x_err_m", "rms x err (m)"), ("rms_theta_err_rad", "rms theta err (rad)"),
        ("rms_y3_m_s2", "rms y3 (m/s^2)"), ("max_abs_u1_v", "max |u1| (V)"), ("max_abs_u2_n", "max |u2| (N)")]
failed = []
def compare(ref, name, limit_pct):
    a, b = s(ref), s(name)
    pid = int(open(f"{out}/{name}.pid").read())
    print(f"{name} vs {ref}: answered by {b.get('controller_origin')} {b.get('controller_node')} "
          f"pid {b.get('controller_pid')} ({b.get('controller_spec')})")
    if b.get("controller_pid") != pid or b.get("controller_origin") != "external":
        failed.append(f"{name}: summary.json does not name the Python controller (pid {pid})")
    for r in (a, b):
        if r.get("diverged") or not r.get("completed"):
            failed.append(f"{name}: a run diverged or did not complete")
    print(f"  {'':22s} {'Rust node':>12s} {'Python':>12s} {'diff':>9s}")
    for k, label in keys:
        x, y = a[k], b[k]
        d = 100.0 * (y - x) / x if x else 0.0
        print(f"  {label:22s} {x:12.6g} {y:12.6g} {d:+8.4f}%")
        if limit_pct is not None and k.startswith("rms") and abs(d) > limit_pct:
            failed.append(f"{name}: {k} {y} differs {d:+.3f} % from {x}")
compare("rust-nominal", "py-f64-nominal", None)
print("  (not asserted: one angle encoder count is 1.53 mrad; a 1e-6 V difference flips a count "
      "sooner or later and the runs become two realisations of the quantisation dither)")
compare("rust-nominal", "py-exact-nominal", 0.0)
# docs/protocol.md's promise: written from that page, the LQG reproduces the Rust node's rms
# figures within 1e-4 relative (0.01 %) with ideal encoders.
compare("rust-ideal", "py-f64-ideal", 0.01)
compare("rust-ideal", "py-f32-ideal", 0.01)
t = s("py-template")
print(f"py-template: own law {t.get('controller_own_law')}, diverged {t.get('diverged')}, "
      f"rms x {t['rms_x_err_m']:.4g} m (against x_ref = 0), max |u1| {t['max_abs_u1_v']:.3g} V")
if t.get("controller_own_law") is not True or t.get("diverged"):
    failed.append("py-template: not run as its own law, or diverged")
if failed:
    print("\n".join("error: " + f for f in failed), file=sys.stderr)
    sys.exit(1)
EOF
# Period by period. With ideal encoders the loop contracts differences, so the float64 and
# float32 commands stay within rounding of the firmware's f32: asserted below 0.1 mV (measured
# 2.6e-5 and 3.7e-5 V; a Kalman gain L 1 % off gives 6.4e-4 V, and only 0.47 % in rms x error,
# which a 1 % rms check alone would pass).
for name in py-f64-nominal py-f64-ideal py-f32-ideal; do
    ref=rust-nominal limit=none
    case $name in *ideal) ref=rust-ideal limit=1e-4 ;; esac
    "$PY" - "$OUT/$ref/run.csv" "$OUT/$name/run.csv" "$name" "$limit" <<'EOF'
import csv, sys
a = list(csv.DictReader(open(sys.argv[1]))); b = list(csv.DictReader(open(sys.argv[2])))
def mx(col):
    return max(abs(float(x[col]) - float(y[col])) for x, y in zip(a, b))
first = next((i for i, (x, y) in enumerate(zip(a, b)) if x["u1_v"] != y["u1_v"]), None)
print(f"{sys.argv[3]}: max |du1| {mx('u1_v'):.3g} V, max |dx| {mx('x_m'):.3g} m, "
      f"max |dtheta| {mx('theta_rad'):.3g} rad, u1 first differs at period {first}")
if len(a) != len(b) or (sys.argv[4] != "none" and mx("u1_v") > float(sys.argv[4])):
    sys.exit(f"error: {sys.argv[3]}: the commands differ by more than {sys.argv[4]} V")
EOF
done
cmp "$OUT/rust-nominal/run.csv" "$OUT/py-exact-nominal/run.csv"
echo "py-exact-nominal: run.csv identical to the Rust node's ($(wc -l <"$OUT/rust-nominal/run.csv") lines)"
cmp "$OUT/rust-setpoint/run.csv" "$OUT/py-exact-setpoint/run.csv"
echo "py-exact-setpoint: run.csv identical to the Rust node's with the set-point step"
echo "run_check: passed"
