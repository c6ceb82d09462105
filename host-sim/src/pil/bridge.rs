//! The PIL bridge: the firmware under QEMU behind the HIL rig's iceoryx2 services, in the seat
//! of the host controller node, so the HIL plant side (`HilLink`, `host-sim hil --attach`)
//! drives the emulated board unchanged.
//!
//! Per sample frame: check it (checksum, session, sequence number as the node does), forward
//! the sample over the UART link ([`PilLink`]), publish the target's command with the same
//! number. A new plant session configures a fresh controller on the target. A refused sample
//! is answered with `FLAG_REJECT` and a reason, like the node does.

use super::link::PilLink;
use crate::hil::services::{
    self, reason, CommandFrame, Endpoint, Frame, FrameHeader, Peer, SampleFrame, Services, Wake,
    FLAG_END, FLAG_REALTIME, FLAG_REJECT, FLAG_RESYNC, FLAG_WAKE_EVENT,
};
use crate::sim::link::ControllerLink;
use anyhow::Context;
use fip_shared::frame::ControllerSettings;
use fip_shared::{status, ActuatorCommand, ControllerMode};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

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
    let ctx = |what: &str| format!("PIL bridge on {:?}: cannot create {what}", opts.service);
    let mut ep: Endpoint<CommandFrame, SampleFrame> = Endpoint {
        subscriber: svc
            .sample
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| ctx("the sample subscriber (another controller attached?)"))?,
        publisher: svc
            .command
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| ctx("the command publisher"))?,
        notifier: svc
            .command_ready
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| ctx("the command notifier"))?,
        listener: svc
            .sample_ready
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| ctx("the sample listener"))?,
        wake: Wake::Event,
    };

    let mut stats = BridgeStats::default();
    // (session id, next expected seq)
    let mut session: Option<(u32, u32)> = None;
    let mut last_sample = Instant::now();
    loop {
        let frame = ep
            .receive_until(Instant::now() + Duration::from_millis(2))
            .map_err(|e| anyhow::anyhow!(e))?;
        let Some(frame) = frame else {
            if session.is_some() && svc.peer(&node) != Peer::Alive {
                anyhow::bail!("PIL bridge: the plant left without ending its session");
            }
            if last_sample.elapsed() > opts.idle_exit {
                anyhow::bail!("PIL bridge: no sample for {:?}", opts.idle_exit);
            }
            continue;
        };
        last_sample = Instant::now();
        let h = frame.header;
        if !frame.verify() {
            stats.refused += 1;
            reject(&ep, h.session, h.seq, reason::CORRUPT);
            continue;
        }
        if h.flags & FLAG_END != 0 {
            if session.is_none_or(|(id, _)| id == h.session) {
                return Ok(stats);
            }
            continue;
        }
        ep.wake = if h.flags & FLAG_WAKE_EVENT != 0 {
            Wake::Event
        } else {
            Wake::BusyPoll
        };
        let resync = h.flags & FLAG_RESYNC != 0;
        match session {
            Some((id, next)) if id == h.session && !resync => {
                let ahead = h.seq.wrapping_sub(next) as i32;
                let realtime_gap = ahead > 0 && h.flags & FLAG_REALTIME != 0;
                if !realtime_gap && (ahead != 0 || frame.sample.seq != h.seq) {
                    stats.refused += 1;
                    let why = if ahead > 0 {
                        reason::OUT_OF_ORDER
                    } else {
                        reason::DUPLICATE
                    };
                    reject(&ep, h.session, h.seq, why);
                    continue;
                }
            }
            Some((id, _)) if id == h.session => {}
            _ => {
                link.configure(opts.mode, opts.settings, 0)
                    .map_err(|e| anyhow::anyhow!("configuring the target: {e}"))?;
                stats.sessions += 1;
            }
        }
        let command = link
            .exchange(&frame.sample)
            .map_err(|e| anyhow::anyhow!("PIL link at sample {}: {e}", h.seq))?;
        let mut out = CommandFrame {
            header: FrameHeader {
                session: h.session,
                seq: h.seq,
                flags: h.flags & FLAG_WAKE_EVENT,
                ..FrameHeader::default()
            },
            command,
        };
        out.seal();
        ep.send(out)
            .map_err(|e| anyhow::anyhow!("PIL bridge: cannot send command {}: {e:?}", h.seq))?;
        stats.forwarded += 1;
        session = Some((h.session, h.seq.wrapping_add(1)));
    }
}

/// Answers sample `seq` with a refusal (zero outputs, `SAFE_HOLD`), as the node does.
fn reject(ep: &Endpoint<CommandFrame, SampleFrame>, session: u32, seq: u32, why: u32) {
    let mut out = CommandFrame {
        header: FrameHeader {
            session,
            seq,
            flags: FLAG_REJECT,
            reason: why,
            ..FrameHeader::default()
        },
        command: ActuatorCommand {
            seq,
            status: status::SAFE_HOLD,
            ..ActuatorCommand::default()
        },
    };
    out.seal();
    let _ = ep.send(out);
}
