//! The PIL bridge: the firmware under QEMU behind the HIL rig's iceoryx2 services, in the seat
//! of the host controller node, so the HIL plant side (`HilLink`, `host-sim hil --attach`)
//! drives the emulated board unchanged.
//!
//! The serve loop is the node's own ([`controller_node::serve`]: frame checks, refusals,
//! session end, the plant's death); what answers a sample here is the target: the sample goes
//! over the UART link ([`PilLink`]) and the target's command is published with the same
//! number. A new plant session configures a fresh controller on the target.

use super::link::PilLink;
use crate::hil::controller_node::{self, Answer, ServePolicy, Stop};
use crate::hil::services::{self, Services, WireSpec};
use crate::sim::link::ControllerLink;
use fip_shared::frame::ControllerSettings;
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use std::io::{Read, Write};
use std::time::Duration;

/// How the bridge runs.
#[derive(Clone, Debug)]
pub struct BridgeOptions {
    /// Rig name (the services are NAME/sample, NAME/command, ...).
    pub service: String,
    /// iceoryx2 file prefix (must match the plant's).
    pub iox_prefix: String,
    /// Controller mode configured on the target for each plant session.
    pub mode: ControllerMode,
    /// Controller settings sent with each configuration.
    pub settings: ControllerSettings,
    /// Return when no sample arrives for this long.
    pub idle_exit: Duration,
}

/// What the bridge did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Samples forwarded and answered.
    pub forwarded: u64,
    /// Samples refused (corrupt, out of order, duplicate).
    pub refused: u64,
    /// Plant sessions served.
    pub sessions: u32,
}

/// Serves plant sessions through `link` until one ends (returns its figures), the plant
/// disappears or nothing arrives for `idle_exit`.
pub fn serve<S: Read + Write>(
    opts: &BridgeOptions,
    link: &mut PilLink<S>,
) -> anyhow::Result<BridgeStats> {
    services::quiet_iceoryx2_log();
    let config = services::iox_config(&opts.iox_prefix)?;
    services::cleanup_dead_nodes(&config);
    let _domain = services::DomainGuard::new(&config);
    let node = services::create_node(&config, "fip-pil-bridge")?;
    let svc = Services::open(&node, &opts.service)?;
    let mut ep = controller_node::take_seat(&svc, &node, &opts.service, "PIL bridge", false)?;
    let policy = ServePolicy {
        who: "PIL bridge",
        idle_slice: Duration::from_millis(2),
        busy_slice: Duration::from_millis(2),
        idle_exit: Some(opts.idle_exit),
        log_refusals: false,
        send_errors_fatal: true,
        watch_termination: false,
        // The hello is checked like the node's: the target runs the nominal coefficients
        // (the image is built from the same generated file) with the settings' limits.
        spec: WireSpec::from_parts(
            opts.mode,
            opts.settings.u1_max_v,
            opts.settings.u2_max_n,
            crate::sim::link::coefficients_hash(&fip_firmware::coefficients::COEFFICIENTS),
            None,
        ),
    };
    let mut target = Target { opts, link };
    let (stop, stats) = controller_node::serve(&policy, &node, &svc, &mut ep, &mut target)?;
    match stop {
        Stop::SessionEnded => Ok(BridgeStats {
            forwarded: stats.forwarded,
            refused: stats.refused,
            sessions: stats.sessions,
        }),
        Stop::PlantDied(_) | Stop::PlantLeft => {
            anyhow::bail!("PIL bridge: the plant left without ending its session")
        }
        Stop::Idle => anyhow::bail!("PIL bridge: no sample for {:?}", opts.idle_exit),
        Stop::Terminated(_) => anyhow::bail!("PIL bridge: terminated"),
        Stop::Refused(why) => anyhow::bail!("PIL bridge: {why}"),
    }
}

/// The bridge's [`Answer`]: the firmware on the target, over the UART link.
struct Target<'a, S: Read + Write> {
    opts: &'a BridgeOptions,
    link: &'a mut PilLink<S>,
}

impl<S: Read + Write> Answer for Target<'_, S> {
    fn reset(&mut self) -> anyhow::Result<()> {
        self.link
            .configure(self.opts.mode, self.opts.settings, 0)
            .map_err(|e| anyhow::anyhow!("configuring the target: {e}"))?;
        Ok(())
    }

    fn answer(&mut self, seq: u32, sample: &SensorSample) -> anyhow::Result<ActuatorCommand> {
        self.link
            .exchange(sample)
            .map_err(|e| anyhow::anyhow!("PIL link at sample {seq}: {e}"))
    }
}
