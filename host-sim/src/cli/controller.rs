//! `host-sim controller`: the controller node of the HIL rig (started by `hil`, or by hand for
//! `hil --attach`).

use super::common::ControllerArg;
use crate::hil::controller_node::{self, ControllerPort, NodeOptions};
use crate::hil::services::ControllerEndpoint;
use crate::hil::{Wake, DEFAULT_IOX_PREFIX, DEFAULT_SERVICE, DEFAULT_WAKE};
use std::process::ExitCode;
use std::time::Duration;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Rig name (the iceoryx2 services are NAME/sample, NAME/command, ...).
    #[arg(long, default_value = DEFAULT_SERVICE)]
    pub service: String,
    /// Controller mode.
    #[arg(long, value_enum, default_value_t = ControllerArg::Coordinated)]
    pub mode: ControllerArg,
    /// The controller's |u1| limit (V), `Config::u1_max_v` (default: the firmware's).
    #[arg(long = "u1-max-v")]
    pub u1_max_v: Option<f32>,
    /// The controller's |u2| limit (N), `Config::u2_max_n` (default: the firmware's).
    #[arg(long = "u2-max-n")]
    pub u2_max_n: Option<f32>,
    /// Serve only the plant of this session (16 hex digits; the plant is `hil --attach
    /// --session TOKEN`); default: any plant whose hello asks for this mode, limits and
    /// coefficients.
    #[arg(long)]
    pub session: Option<String>,
    /// UDP echo only: how to wait (over iceoryx2 the node follows the plant's strategy).
    #[arg(long, value_enum, default_value_t = DEFAULT_WAKE, hide = true)]
    pub wake: Wake,
    /// File prefix of the iceoryx2 resources (must match the plant's).
    #[arg(long, default_value = DEFAULT_IOX_PREFIX)]
    pub iox_prefix: String,
    /// Exit when the first plant session ends (else serve plants until SIGINT/SIGTERM).
    #[arg(long)]
    pub once: bool,
    /// Exit (non-zero) if no sample arrives for this long (s).
    #[arg(long = "idle-exit-s")]
    pub idle_exit_s: Option<f64>,
    /// Run on this CPU only.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Run under SCHED_FIFO at this priority (1-99, needs CAP_SYS_NICE), memory locked. The
    /// node blocks on events while the plant does; a busy-polling plant with this is refused by
    /// `hil`.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Answer with the sample's seq and time only (link benchmarks).
    #[arg(long)]
    pub echo: bool,
    /// Echo over UDP to this plant address instead of iceoryx2 (benchmark twin).
    #[arg(long, hide = true)]
    pub udp_peer: Option<String>,
    /// Parameter file of the plant (with `--design-for params`: the node designs its
    /// controller for it, as `hil --design-for params` does for the plant side).
    #[arg(long)]
    pub params: Option<std::path::PathBuf>,
    /// The plant the controller is designed for (`nominal`: the compiled-in coefficients).
    #[arg(long = "design-for", value_enum, default_value_t = super::common::DesignFor::Nominal)]
    pub design_for: super::common::DesignFor,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    run_with_port(args, |seat| seat)
}

/// [`run`] with the node's seat wrapped by `port` ([`controller_node::run_with_port`]: a test's
/// node tampers with its answers there; the shipped binary uses the seat as it is).
pub fn run_with_port<P: ControllerPort>(
    args: Args,
    port: impl FnOnce(ControllerEndpoint) -> P,
) -> anyhow::Result<ExitCode> {
    if let Some(cpu) = args.cpu {
        crate::realtime::affinity::pin_forever(cpu)
            .map_err(|e| anyhow::anyhow!("--cpu {cpu}: {e}"))?;
    }
    if let Some(p) = args.rt_priority {
        crate::realtime::affinity::set_fifo(p)
            .map_err(|e| anyhow::anyhow!("--rt-priority {p}: {e}"))?;
        crate::realtime::affinity::lock_memory().map_err(|e| anyhow::anyhow!("mlockall: {e}"))?;
    }
    if let Some(peer) = &args.udp_peer {
        crate::hil::udp::serve_echo(peer, args.wake)?;
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(v) = args.u1_max_v {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("--u1-max-v {v} must be a positive voltage");
        }
    }
    if let Some(v) = args.u2_max_n {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("--u2-max-n {v} must be a positive force");
        }
    }
    let session = args
        .session
        .as_deref()
        .map(crate::hil::handshake::parse_session)
        .transpose()?;
    let idle_exit = match args.idle_exit_s {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            anyhow::bail!("--idle-exit-s {s} must be positive")
        }
        Some(s) => Some(Duration::from_secs_f64(s)),
        None => None,
    };
    let coefficients = match (args.design_for, &args.params) {
        (super::common::DesignFor::Nominal, _) => None,
        (super::common::DesignFor::Params, None) => {
            anyhow::bail!("--design-for params needs --params FILE")
        }
        (super::common::DesignFor::Params, Some(p)) => {
            Some(crate::sim::scenario::design_for(&crate::Params::load(p)?)?)
        }
    };
    let opts = NodeOptions {
        coefficients,
        service: args.service,
        iox_prefix: args.iox_prefix,
        mode: args.mode.into(),
        u1_max_v: args.u1_max_v,
        u2_max_n: args.u2_max_n,
        session,
        echo: args.echo,
        once: args.once,
        idle_exit,
    };
    controller_node::run_with_port(&opts, port)
}
