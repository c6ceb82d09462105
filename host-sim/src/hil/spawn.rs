//! Starting and stopping the controller node process (`host-sim controller ...`).

use fip_shared::ControllerMode;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// What the node process is started with.
#[derive(Clone, Debug)]
pub struct NodeCommand {
    /// The `host-sim` executable.
    pub exe: PathBuf,
    /// Rig name.
    pub service: String,
    /// iceoryx2 file prefix.
    pub iox_prefix: String,
    /// Controller mode.
    pub mode: ControllerMode,
    /// Pin the node to this CPU (`--cpu`).
    pub cpu: Option<usize>,
    /// Run the node under SCHED_FIFO at this priority (`--rt-priority`).
    pub rt_priority: Option<i32>,
    /// Echo the sample's seq/time back instead of running the controller (link benchmarks).
    pub echo: bool,
    /// The controller's |u1| limit (`--u1-max-v`; default: the firmware's).
    pub u1_max_v: Option<f32>,
    /// The controller's |u2| limit (`--u2-max-n`; default: the firmware's).
    pub u2_max_n: Option<f32>,
    /// The session the node serves (`--session`; set by [`super::HilLink::spawn_and_connect`]).
    pub session: Option<u64>,
    /// Design the node's controller for this parameter file (`--params P --design-for
    /// params`), with the coefficients that design gives (what the plant's hello asks for);
    /// `None`: the nominal coefficients.
    pub design: Option<(PathBuf, fip_firmware::Coefficients)>,
    /// Further arguments (a test's node takes its faults there).
    pub extra: Vec<String>,
}

impl NodeCommand {
    /// The node for rig `service`, started from this very executable.
    pub fn this_exe(service: &str, iox_prefix: &str, mode: ControllerMode) -> anyhow::Result<Self> {
        Ok(Self {
            exe: std::env::current_exe()
                .map_err(|e| anyhow::anyhow!("cannot locate the host-sim executable: {e}"))?,
            service: service.into(),
            iox_prefix: iox_prefix.into(),
            mode,
            cpu: None,
            rt_priority: None,
            echo: false,
            u1_max_v: None,
            u2_max_n: None,
            session: None,
            design: None,
            extra: Vec::new(),
        })
    }

    /// The controller the node runs (mode, limits, and the nominal coefficients or those of
    /// [`Self::design`]).
    pub fn spec(&self) -> crate::sim::link::ControllerSpec {
        let mut config = fip_firmware::Config::default();
        if let Some(v) = self.u1_max_v {
            config.u1_max_v = v;
        }
        if let Some(v) = self.u2_max_n {
            config.u2_max_n = v;
        }
        let mut spec = crate::sim::link::ControllerSpec::new(self.mode, config);
        if let Some((_, c)) = &self.design {
            spec.coefficients = *c;
        }
        spec
    }

    /// The command line (after the executable).
    pub fn args(&self) -> Vec<String> {
        let mut a = vec![
            "controller".to_string(),
            "--service".into(),
            self.service.clone(),
            "--mode".into(),
            self.mode.name().into(),
            "--iox-prefix".into(),
            self.iox_prefix.clone(),
            "--once".into(),
        ];
        if self.echo {
            a.push("--echo".into());
        }
        if let Some(v) = self.u1_max_v {
            a.push("--u1-max-v".into());
            a.push(v.to_string());
        }
        if let Some(v) = self.u2_max_n {
            a.push("--u2-max-n".into());
            a.push(v.to_string());
        }
        if let Some((p, _)) = &self.design {
            a.push("--params".into());
            a.push(p.display().to_string());
            a.push("--design-for".into());
            a.push("params".into());
        }
        if let Some(t) = self.session {
            a.push("--session".into());
            a.push(super::handshake::format_session(t));
        }
        if let Some(cpu) = self.cpu {
            a.push("--cpu".into());
            a.push(cpu.to_string());
        }
        if let Some(p) = self.rt_priority {
            a.push("--rt-priority".into());
            a.push(p.to_string());
        }
        a.extend(self.extra.iter().cloned());
        a
    }

    /// Starts the node (stderr shared with this process, so its messages are seen).
    pub fn spawn(&self) -> anyhow::Result<NodeProcess> {
        spawn_exe(&self.exe, &self.args())
    }
}

/// Starts `exe args...` with stdin/stdout detached.
pub fn spawn_exe(exe: &Path, args: &[String]) -> anyhow::Result<NodeProcess> {
    let child = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| anyhow::anyhow!("cannot start {} {}: {e}", exe.display(), args.join(" ")))?;
    Ok(NodeProcess { child: Some(child) })
}

/// A running node process; stopped (politely, then by force) when dropped.
#[derive(Debug)]
pub struct NodeProcess {
    child: Option<Child>,
}

impl NodeProcess {
    /// Its process id.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// `Some(description)` once the process has exited.
    pub fn exit_status(&mut self) -> Option<String> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(status)) => Some(describe(status)),
            Ok(None) => None,
            Err(e) => Some(format!("unknown exit ({e})")),
        }
    }

    /// Waits up to `grace` for it to exit by itself, then asks it to (SIGTERM) and waits a
    /// second more, then kills it; returns how it ended.
    pub fn finish(&mut self, grace: Duration) -> Option<String> {
        let mut child = self.child.take()?;
        if let Some(s) = wait_for(&mut child, grace) {
            return Some(s);
        }
        // SAFETY: kill(2) on our own child's pid, which is not reaped yet (so not reused).
        unsafe {
            libc::kill(child.id() as i32, libc::SIGTERM);
        }
        if let Some(s) = wait_for(&mut child, Duration::from_secs(1)) {
            return Some(format!("{s} (after SIGTERM)"));
        }
        let _ = child.kill();
        child
            .wait()
            .ok()
            .map(|s| format!("{} (killed)", describe(s)))
    }

    /// Asks it to stop now (SIGTERM), then kills it after a second.
    pub fn stop_now(&mut self) -> Option<String> {
        self.finish(Duration::ZERO)
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        self.finish(Duration::from_secs(2));
    }
}

/// Waits up to `limit` for `child` to exit.
fn wait_for(child: &mut Child, limit: Duration) -> Option<String> {
    let until = Instant::now() + limit;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Some(describe(status)),
            Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(2)),
            Ok(None) => return None,
            Err(e) => return Some(format!("unknown exit ({e})")),
        }
    }
}

fn describe(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown exit".into(),
    }
}
