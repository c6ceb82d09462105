//! Helpers for the integration tests in this directory.

use fip_shared::ActuatorCommand;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// `host-sim ARGS`, run to its end (status and both outputs).
pub fn host_sim(args: &[&str]) -> Output {
    Command::new(host_sim_bin()).args(args).output().unwrap()
}

/// `host-sim ARGS`, which must succeed: its standard output (the test fails with both outputs
/// otherwise).
pub fn host_sim_ok(args: &[&str]) -> String {
    let o = host_sim(args);
    assert!(
        o.status.success(),
        "host-sim {args:?}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The `host-sim` binary of the profile these tests were built with, built once on first use
/// (`cargo build -p fip-host-sim --bin host-sim`; `CARGO_BIN_EXE_*` does not cross crates).
pub fn host_sim_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test>-<hash>
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("test executable lives in target/<profile>/deps");
        let target_dir = profile_dir.parent().expect("target dir");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args([
            "build",
            "--quiet",
            "-p",
            "fip-host-sim",
            "--bin",
            "host-sim",
        ])
        .env("CARGO_TARGET_DIR", target_dir);
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("run cargo build for host-sim");
        assert!(status.success(), "cargo build of host-sim failed: {status}");
        let bin = profile_dir.join("host-sim");
        assert!(bin.exists(), "{} missing after the build", bin.display());
        bin
    })
    .clone()
}

/// A rig name and an iceoryx2 file prefix unique to this process and `tag`, so parallel tests
/// never share resources and each can check that it left none behind.
pub fn unique_rig(tag: &str) -> (String, String) {
    let tag: String = tag.chars().filter(|c| c.is_ascii_alphanumeric()).collect();
    let pid = std::process::id();
    (format!("fip/test/{pid}/{tag}"), format!("fipt{pid}{tag}_"))
}

/// Files and directories under /dev/shm and /tmp/iceoryx2 whose name contains `prefix`.
pub fn iox_leftovers(prefix: &str) -> Vec<PathBuf> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if e.file_name().to_string_lossy().contains(prefix) {
                out.push(p.clone());
            }
            if p.is_dir() {
                walk(&p, prefix, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(Path::new("/dev/shm"), prefix, &mut out);
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out
}

/// Every field of a command as raw bits, for bit-identity comparisons.
pub fn command_bits(c: &ActuatorCommand) -> Vec<u64> {
    let t = &c.telemetry;
    let f = |x: f32| u64::from(x.to_bits());
    vec![
        u64::from(c.seq),
        u64::from(c.status),
        c.t_us,
        f(c.u1_v),
        f(c.u2_n),
        f(t.x_ref_m),
        f(t.theta_ref_rad),
        f(t.y3_ref_m_s2),
        f(t.u_ad1),
        f(t.u_ad2),
        f(t.norm_m),
        f(t.norm_n),
        f(t.reserved),
        u64::from(t.faults.non_finite),
        u64::from(t.faults.out_of_range),
        u64::from(t.faults.time_jump),
        u64::from(t.faults.time_repeat),
    ]
}

/// A fresh, empty output directory for one test.
pub fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fip-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create test output dir");
    d
}

/// A child killed (and reaped) if the test fails before waiting for it.
pub struct Proc(pub Option<Child>);

impl Proc {
    /// The child, still owned.
    pub fn get(&mut self) -> &mut Child {
        self.0.as_mut().expect("child still owned")
    }

    /// Waits up to `limit` for the child to end (killed, and the test failed, past it).
    pub fn wait(mut self, limit: Duration) -> Output {
        let mut child = self.0.take().unwrap();
        let until = Instant::now() + limit;
        while child.try_wait().unwrap().is_none() {
            if Instant::now() > until {
                let _ = child.kill();
                let o = child.wait_with_output().unwrap();
                panic!("hung; stderr: {}", String::from_utf8_lossy(&o.stderr));
            }
            // A poll: the deadline around it only catches a hang.
            std::thread::sleep(Duration::from_millis(5));
        }
        child.wait_with_output().unwrap()
    }
    /// Sends `sig` (e.g. `-INT`) to the child with kill(1).
    pub fn signal(&self, sig: &str) {
        let pid = self.0.as_ref().unwrap().id().to_string();
        assert!(Command::new("kill")
            .args([sig, &pid])
            .status()
            .unwrap()
            .success());
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The path of the test binary `fip-test-node`: `host-sim controller` with injected faults
/// (`tests/bin/test_node.rs`). A macro, so that cargo's `CARGO_BIN_EXE_` of the calling test
/// is read (cargo builds the binary for the tests of this package).
#[macro_export]
macro_rules! test_node_bin {
    () => {
        std::path::PathBuf::from(env!("CARGO_BIN_EXE_fip-test-node"))
    };
}

/// A child whose standard error is read line by line as it comes, so a test can wait for what
/// the process says (that it attached, stalled, noticed a death) instead of sleeping.
pub struct Watched {
    proc: Proc,
    lines: Receiver<String>,
    /// Standard error so far, one line each.
    pub seen: Vec<String>,
}

impl Watched {
    /// Starts `cmd` with stdin and stdout closed and stderr read here.
    pub fn spawn(cmd: &mut Command) -> Self {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let err = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            proc: Proc(Some(child)),
            lines: rx,
            seen: Vec::new(),
        }
    }

    /// Waits for a line of standard error containing `needle` and returns it. `hang_guard`
    /// only catches a hang (the test fails past it, with what was said); it is not a bound on
    /// how fast the process is.
    pub fn wait_for_line(&mut self, needle: &str, hang_guard: Duration) -> String {
        if let Some(l) = self.seen.iter().find(|l| l.contains(needle)) {
            return l.clone();
        }
        let until = Instant::now() + hang_guard;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    let hit = line.contains(needle);
                    self.seen.push(line.clone());
                    if hit {
                        return line;
                    }
                }
                Err(RecvTimeoutError::Timeout) => panic!(
                    "no line with {needle:?} within the hang guard {hang_guard:?}; stderr:\n{}",
                    self.seen.join("\n")
                ),
                Err(RecvTimeoutError::Disconnected) => panic!(
                    "the process ended without a line with {needle:?}; stderr:\n{}",
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// The child.
    pub fn child(&mut self) -> &mut Child {
        self.proc.get()
    }

    /// Sends `sig` (e.g. `-STOP`) with kill(1).
    pub fn signal(&self, sig: &str) {
        self.proc.signal(sig)
    }

    /// Kills the child (SIGKILL: no chance to clean up) and reaps it.
    pub fn kill(&mut self) {
        let c = self.proc.get();
        c.kill().unwrap();
        c.wait().unwrap();
    }

    /// Waits for the child to end (killed, and the test failed, past `hang_guard`: a hang, not
    /// a speed bound); returns its status and its whole standard error.
    pub fn wait(mut self, hang_guard: Duration) -> (ExitStatus, String) {
        let mut child = self.proc.0.take().unwrap();
        let until = Instant::now() + hang_guard;
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > until {
                let _ = child.kill();
                let _ = child.wait();
                self.drain();
                panic!(
                    "hung past {hang_guard:?}; stderr:\n{}",
                    self.seen.join("\n")
                );
            }
            // Lines as they come (this is the wait itself, not a pause).
            if let Ok(line) = self.lines.recv_timeout(Duration::from_millis(5)) {
                self.seen.push(line);
            }
        };
        self.drain();
        (status, self.seen.join("\n"))
    }

    /// Reads what is left of standard error (the reader ends with the pipe).
    fn drain(&mut self) {
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(line);
        }
    }
}

pub mod faults {
    //! A fault-injecting [`ControllerLink`] decorator: the commands of chosen samples are made
    //! non-finite or pushed beyond the rig's limits, or the exchange fails, between the runner
    //! and a real link. Test code only: the runner and the links have no fault branch.

    use fip_host_sim::sim::link::{ControllerLink, ControllerSpec, LinkError, LiveCounters};
    use fip_shared::{ActuatorCommand, SensorSample};
    use serde_json::{Map, Value};

    /// What happens to the command of one sample.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub enum Fault {
        /// u1 becomes this value (NaN, infinite, 5000 V, ...).
        U1(f32),
        /// u2 becomes this value.
        U2(f32),
        /// The exchange fails with a protocol error (the far side said something wrong).
        Fail,
    }

    /// `inner` with `faults` at their samples (seq, fault).
    pub struct Faulty<L: ControllerLink> {
        /// The link decorated.
        pub inner: L,
        /// (sample number, fault), any order.
        pub faults: Vec<(u32, Fault)>,
    }

    impl<L: ControllerLink> ControllerLink for Faulty<L> {
        fn configure(&mut self, spec: &ControllerSpec) -> Result<(), LinkError> {
            self.inner.configure(spec)
        }

        fn name(&self) -> String {
            self.inner.name()
        }

        fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
            let mut cmd = self.inner.exchange(sample)?;
            for (_, f) in self.faults.iter().filter(|(k, _)| *k == sample.seq) {
                match *f {
                    Fault::U1(v) => cmd.u1_v = v,
                    Fault::U2(v) => cmd.u2_n = v,
                    Fault::Fail => {
                        return Err(LinkError::Protocol(format!(
                            "injected fault at sample {}",
                            sample.seq
                        )))
                    }
                }
            }
            Ok(cmd)
        }

        fn live_counters(&self) -> LiveCounters {
            self.inner.live_counters()
        }

        fn command_arrival_s(&self) -> f64 {
            self.inner.command_arrival_s()
        }

        fn finish(&mut self) -> Map<String, Value> {
            self.inner.finish()
        }
    }
}

/// The summary.json written into `dir`.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Sample k of a smooth synthetic sequence on the 2 ms grid (the controller tests' input).
pub fn sine_sample(k: u32) -> fip_shared::SensorSample {
    let t = k as f32 * 0.002;
    fip_shared::SensorSample {
        seq: k,
        t_us: k as u64 * 2000,
        y1_m: 0.02 * libm::sinf(t),
        y2_rad: 0.1 * libm::cosf(2.0 * t),
        y3_m_s2: libm::sinf(40.0 * t),
        ..Default::default()
    }
}

pub mod pil {
    //! Helpers of the QEMU and PIL tests: the image (built once per test binary), a generated
    //! sample sequence, and bitwise comparison of commands.

    use fip_host_sim::sim::link::{ControllerLink, LinkError};
    use fip_shared::{ActuatorCommand, SensorSample, SAMPLE_PERIOD_US};
    use std::path::PathBuf;
    use std::sync::OnceLock;

    /// The PIL image, built (or reused) once for this process.
    pub fn firmware_elf() -> PathBuf {
        static ELF: OnceLock<Result<PathBuf, String>> = OnceLock::new();
        ELF.get_or_init(|| fip_host_sim::firmware_image::locate(None).map_err(|e| format!("{e:#}")))
            .clone()
            .unwrap_or_else(|e| panic!("building the firmware image: {e}"))
    }

    /// A fresh directory for one test's QEMU files, below the cargo target directory.
    pub fn scratch(name: &str) -> PathBuf {
        let dir = fip_host_sim::firmware_image::workspace_root()
            .join("target")
            .join("pil-tests")
            .join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("creating the scratch directory");
        dir
    }

    /// `n` samples that exercise the controller: smooth motion plus a few refused samples
    /// (NaN, out of range, a time jump) so fault paths run on both builds.
    pub fn samples(n: u32) -> Vec<SensorSample> {
        let mut t_us = 0u64;
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.002;
                let mut s = SensorSample {
                    seq: k,
                    t_us,
                    y1_m: (0.05 * (2.1 * t).sin()) as f32,
                    y2_rad: (0.17 * (-1.3 * t).exp() * (5.0 * t).cos()) as f32,
                    y3_m_s2: (0.8 * (31.0 * t).sin() + 0.1 * (97.0 * t).cos()) as f32,
                    ..Default::default()
                };
                match k {
                    300 => s.y2_rad = f32::NAN,
                    301 => s.y3_m_s2 = f32::INFINITY,
                    450 => s.y1_m = 1.0e6,
                    _ => {}
                }
                t_us += if k == 600 {
                    3 * SAMPLE_PERIOD_US
                } else {
                    SAMPLE_PERIOD_US
                };
                s
            })
            .collect()
    }

    /// Every field of a command as raw bits (so NaN equals NaN and -0 differs from +0).
    pub use super::command_bits as bits;

    /// A link that keeps every command passing through it.
    pub struct Recording<'a> {
        /// The link recorded.
        pub inner: &'a mut dyn ControllerLink,
        /// The commands, in order.
        pub commands: Vec<ActuatorCommand>,
    }

    impl ControllerLink for Recording<'_> {
        fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
            let c = self.inner.exchange(sample)?;
            self.commands.push(c);
            Ok(c)
        }
    }
}

pub mod fuzz {
    //! The property-based fuzz tests' shared set-up (proptest): the number of cases and where a
    //! failure is kept.

    use proptest::strategy::Strategy;
    use proptest::test_runner::{Config, FileFailurePersistence};

    /// Steps of [`uniform_f32`] and [`uniform_f64`] over their range.
    const STEPS: u32 = 1 << 24;

    /// Uniform f32 in `[lo, hi]`, drawn as an integer step: proptest's own float range sampler
    /// trips a debug assertion of its own on some seeds (`float_samplers.rs`, "self.low - result
    /// < initial.step"; `.ci/fuzz` met it once in 1.8 million cases).
    pub fn uniform_f32(lo: f32, hi: f32) -> impl Strategy<Value = f32> + Clone {
        (0..=STEPS).prop_map(move |i| lo + (hi - lo) * (i as f32 / STEPS as f32))
    }

    /// Uniform f64 in `[lo, hi]`, as [`uniform_f32`].
    pub fn uniform_f64(lo: f64, hi: f64) -> impl Strategy<Value = f64> + Clone {
        (0..=STEPS).prop_map(move |i| lo + (hi - lo) * (f64::from(i) / f64::from(STEPS)))
    }

    /// Cases per property when `PROPTEST_CASES` is not set: the gate's figure.
    pub const GATE_CASES: u32 = 10_000;

    /// The configuration of the properties of `target` (the test file's name): `PROPTEST_CASES`
    /// cases (default [`GATE_CASES`]), failures kept in `tests/proptest-regressions/TARGET.txt`
    /// and replayed before the random cases on every run.
    pub fn config(target: &str) -> Config {
        let cases = std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(GATE_CASES);
        let file = format!(
            "{}/proptest-regressions/{target}.txt",
            env!("CARGO_MANIFEST_DIR")
        );
        Config {
            cases,
            failure_persistence: Some(Box::new(FileFailurePersistence::Direct(Box::leak(
                file.into_boxed_str(),
            )))),
            ..Config::default()
        }
    }
}

/// The real-time tier's judgement of a failed criterion (`bash .ci/realtime`): the machine's,
/// and a retry allowed, only where the run's own measurement (summary.json's `machine`) shows
/// it: the hypervisor took more than its steal limit while the run kept its CPUs busy, or the
/// wake-up probe (a thread above the run's priority that only sleeps) woke late more often than
/// the run may be late. Otherwise the loop's. A run that let its CPUs idle makes its own steal
/// (a halted vCPU comes back late), so that steal is not the machine's.
pub mod realtime_tier {
    use serde_json::Value;

    /// The CPUs' idle share over the run (0 with the CPU keepers running).
    pub fn idle_share(s: &Value) -> f64 {
        let m = &s["machine"];
        let cpus = m["per_cpu"].as_array().map_or(1, Vec::len).max(1) as f64;
        m["idle_s"].as_f64().unwrap_or(0.0) / (m["interval_s"].as_f64().unwrap_or(1.0) * cpus)
    }

    /// Whether the machine, not the loop, is to blame for a failed criterion of run `s`.
    pub fn machine_to_blame(s: &Value) -> bool {
        let m = &s["machine"];
        (m["steal_above_limit"] == true && idle_share(s) < 0.05)
            || m["wakeup_probe"]["above_limit"] == true
    }

    /// The machine's figures of run `s` in one line.
    pub fn machine_line(s: &Value) -> String {
        let m = &s["machine"];
        format!(
            "steal {:.3} s = {:.2} % of the CPUs over {:.1} s (limit {:.0} %), CPUs idle {:.1} %, \
             {} interrupts, load {}; wake-up probe: {} of {} wake-ups later than {} us ({:.3} %, \
             limit {:.1} %), {} over 1 ms, max {:.0} us",
            m["steal_s"].as_f64().unwrap_or(f64::NAN),
            m["steal_share"].as_f64().unwrap_or(f64::NAN) * 100.0,
            m["interval_s"].as_f64().unwrap_or(f64::NAN),
            m["steal_share_limit"].as_f64().unwrap_or(f64::NAN) * 100.0,
            idle_share(s) * 100.0,
            m["interrupts"],
            m["load_average_1min"],
            m["wakeup_probe"]["late"],
            m["wakeup_probe"]["wakeups"],
            m["wakeup_probe"]["slack_us"],
            m["wakeup_probe"]["late_share"].as_f64().unwrap_or(f64::NAN) * 100.0,
            m["wakeup_probe"]["late_share_limit"]
                .as_f64()
                .unwrap_or(f64::NAN)
                * 100.0,
            m["wakeup_probe"]["late_1ms"],
            m["wakeup_probe"]["max_late_us"]
                .as_f64()
                .unwrap_or(f64::NAN)
        )
    }

    /// Fails the test for criterion `what` of run `s`, saying whose the failure is:
    /// `RETRY ALLOWED: the machine, not the loop` (the tier runs the test once more) or the
    /// loop's, with the machine's figures either way.
    pub fn fail(what: &str, s: &Value) -> ! {
        if machine_to_blame(s) {
            panic!(
                "{what}\nRETRY ALLOWED: the machine, not the loop: {}",
                machine_line(s)
            );
        }
        panic!(
            "{what}\nthe loop's (the machine: {}; a run whose CPUs idle makes its own steal)",
            machine_line(s)
        );
    }

    /// Whether this process may use SCHED_FIFO (tried on a thread that ends at once).
    pub fn fifo_permitted() -> bool {
        std::thread::spawn(|| fip_host_sim::realtime::affinity::set_fifo(1).is_ok())
            .join()
            .unwrap_or(false)
    }
}

#[path = "support/budgets.rs"]
pub mod budgets;
