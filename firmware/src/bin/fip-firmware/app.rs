//! The link protocol on the target: frames in, controller steps, frames out.
//!
//! Host to target: `Config` (fresh controller in a mode), `Sample` (one step), `StatsRequest`,
//! `Stop`. A sample whose seq equals the last one answered is answered again from the stored
//! command without a new step (the host resends when an answer was lost), so a step never runs
//! twice for one sample. A refused frame is counted and answered with `Nack`.

use super::log::{log_info, log_warn};
use super::meter::Meter;
use super::stack;
use super::uart::Uart;
use cortex_m_semihosting::{debug, hprintln};
use fip_firmware::{ActuatorCommand, Controller, ControllerMode};
use fip_shared::frame::{
    self, ControllerSettings, Deframer, FirmwareStats, Message, StepStats, MAX_FRAME,
};

/// Clock the budget is stated at (Hz): an STM32F4-class Cortex-M4F.
const CLOCK_HZ: u32 = 168_000_000;
/// Instructions (cycles at one per instruction) in one 2 ms period at [`CLOCK_HZ`].
const BUDGET_INSTRUCTIONS: u32 = CLOCK_HZ / fip_shared::SAMPLE_RATE_HZ;

fn send(link: &Uart, msg: &Message) {
    let mut out = [0u8; MAX_FRAME];
    let n = frame::encode(msg, &mut out);
    link.put_all(&out[..n]);
}

/// A fresh controller in `mode`, configured by the host's settings; refused settings (see
/// `fip_firmware::settings`) leave the default configuration running, and the `config` log
/// line says so.
fn make_controller(mode: ControllerMode, s: &ControllerSettings) -> Controller {
    let mut c = Controller::new(mode);
    if let Err(_e) = c.configure(s) {
        log_warn!("settings refused: {}", defmt::Display2Format(&_e));
    }
    c
}

/// Serves the link until `Stop`.
pub fn run() -> ! {
    let link = Uart::UART0;
    link.init();
    Uart::UART1.init();
    let meter = Meter::new();
    let check = meter.check();
    hprintln!(
        "fip-firmware: start; link on UART0; meter self-check {} of {} instructions",
        check,
        Meter::KNOWN_BLOCK
    );
    log_info!(
        "fip-firmware start: budget {=u32} instructions per step at {=u32} MHz; meter check {=u32}/{=u32}",
        BUDGET_INSTRUCTIONS,
        CLOCK_HZ / 1_000_000,
        check,
        Meter::KNOWN_BLOCK
    );

    let mut controller = Controller::new(ControllerMode::default());
    let mut deframer = Deframer::new();
    let mut stats = FirmwareStats {
        stack_painted_bytes: stack::PAINTED_BYTES,
        ..Default::default()
    };
    let mut last: Option<(ActuatorCommand, StepStats)> = None;
    let mut budget = BUDGET_INSTRUCTIONS;
    loop {
        let Some(result) = deframer.push(link.get()) else {
            continue;
        };
        let msg = match result {
            Ok(m) => m,
            Err(_e) => {
                stats.bad_frames = stats.bad_frames.wrapping_add(1);
                log_warn!(
                    "refused frame #{=u32}: {}",
                    stats.bad_frames,
                    defmt::Debug2Format(&_e)
                );
                send(
                    &link,
                    &Message::Nack {
                        bad_frames: stats.bad_frames,
                    },
                );
                continue;
            }
        };
        match msg {
            Message::Config {
                mode,
                budget_instructions,
                settings,
            } => {
                controller = make_controller(mode, &settings);
                last = None;
                budget = if budget_instructions == 0 {
                    BUDGET_INSTRUCTIONS
                } else {
                    budget_instructions
                };
                log_info!(
                    "config: mode {=str}, budget {=u32} instructions, u1 limit {=f32} V, u2 limit {=f32} N, observer {=u32}, refused frames so far {=u32}",
                    mode.name(),
                    budget,
                    settings.u1_max_v,
                    settings.u2_max_n,
                    settings.observer,
                    stats.bad_frames
                );
                send(
                    &link,
                    &Message::ConfigAck {
                        mode,
                        budget_instructions: budget,
                    },
                );
            }
            Message::Sample(sample) => {
                if let Some((command, step)) = last.filter(|(c, _)| c.seq == sample.seq) {
                    stats.repeats = stats.repeats.wrapping_add(1);
                    send(
                        &link,
                        &Message::Command {
                            command,
                            stats: step,
                        },
                    );
                    continue;
                }
                let mut command = ActuatorCommand::default();
                let instructions = meter.measure(&mut || command = controller.step(&sample));
                stats.steps = stats.steps.wrapping_add(1);
                stats.max_step_instructions = stats.max_step_instructions.max(instructions);
                if instructions > budget {
                    stats.overruns = stats.overruns.wrapping_add(1);
                    log_warn!(
                        "overrun: step {=u32} took {=u32} instructions (budget {=u32})",
                        sample.seq,
                        instructions,
                        budget
                    );
                }
                let faults = command.telemetry.faults.total();
                if faults != last.map_or(0, |(c, _)| c.telemetry.faults.total()) {
                    log_info!("controller fault counters: {=u32} refused samples", faults);
                }
                let step = StepStats {
                    instructions,
                    overruns: stats.overruns,
                };
                last = Some((command, step));
                send(
                    &link,
                    &Message::Command {
                        command,
                        stats: step,
                    },
                );
            }
            Message::StatsRequest => {
                stats.stack_peak_bytes = stack::peak_bytes();
                send(&link, &Message::Stats(stats));
            }
            Message::Stop => {
                stats.stack_peak_bytes = stack::peak_bytes();
                let uart_overruns = link.take_overruns();
                log_info!(
                    "stop: {=u32} steps, {=u32} refused frames, {=u32} overruns, max {=u32} instructions, stack peak {=u32} B, uart overruns {=u32}",
                    stats.steps,
                    stats.bad_frames,
                    stats.overruns,
                    stats.max_step_instructions,
                    stats.stack_peak_bytes,
                    uart_overruns
                );
                hprintln!(
                    "fip-firmware: stop after {} steps, {} refused frames, stack peak {} bytes, uart overruns {}",
                    stats.steps,
                    stats.bad_frames,
                    stats.stack_peak_bytes,
                    uart_overruns
                );
                debug::exit(debug::EXIT_SUCCESS);
            }
            // Target-to-host kinds are not expected here: count them as refused.
            Message::ConfigAck { .. }
            | Message::Command { .. }
            | Message::Stats(_)
            | Message::Nack { .. } => {
                stats.bad_frames = stats.bad_frames.wrapping_add(1);
                send(
                    &link,
                    &Message::Nack {
                        bad_frames: stats.bad_frames,
                    },
                );
            }
        }
    }
}
