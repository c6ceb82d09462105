//! The mps2-an386 board behind the link service ([`fip_firmware::service`]): UART0 bytes in,
//! frames to the service, its frames out; the SysTick meter around each step. No control timer
//! here: a period runs as soon as a sample has arrived (lockstep only), which is what the
//! instruction metering needs. Start-up and end of run are printed over semihosting.

use super::log::{log_info, log_warn};
use super::meter::Meter;
use super::stack;
use super::uart::Uart;
use cortex_m_semihosting::{debug, hprintln};
use fip_firmware::service::{Board, Event, Service};
use fip_firmware::ControllerMode;
use fip_shared::frame::{
    self, board, clock_source, Deframer, Hello, Message, OutputFullScale, MAX_FRAME,
};

/// Clock the budget is stated at (Hz): an STM32F4-class Cortex-M4F.
const CLOCK_HZ: u32 = 168_000_000;
/// Instructions (cycles at one per instruction) in one 2 ms period at [`CLOCK_HZ`].
const BUDGET_INSTRUCTIONS: u32 = CLOCK_HZ / fip_shared::SAMPLE_RATE_HZ;

/// The board's side of the service: the link UART, the meter, the painted stack.
struct Mps2 {
    link: Uart,
    meter: Meter,
}

impl Board for Mps2 {
    fn measure(&mut self, f: &mut dyn FnMut()) -> u32 {
        self.meter.measure(f)
    }

    fn send(&mut self, msg: &Message) {
        let mut out = [0u8; MAX_FRAME];
        let n = frame::encode(msg, &mut out);
        self.link.put_all(out.get(..n).unwrap_or(&[]));
    }

    fn stack_peak_bytes(&mut self) -> u32 {
        stack::peak_bytes()
    }
}

/// Serves the link until `Stop`.
pub fn run() -> ! {
    let link = Uart::link();
    link.init();
    Uart::log().init();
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
    let mut board = Mps2 { link, meter };
    // No output stage on this board: nothing clips, so no full scale to respect; no reset
    // flags to read.
    let hello = Hello {
        board: board::MPS2_AN386,
        uart_baud: super::uart::BAUD,
        full_scale: OutputFullScale::NONE,
        reset_cause: 0,
        clock: clock_source::RESET_CLOCK,
    };
    let mut service = Service::new(
        ControllerMode::default(),
        hello,
        BUDGET_INSTRUCTIONS,
        stack::PAINTED_BYTES,
    );
    service.say_hello(&mut board);
    let mut deframer = Deframer::new();
    loop {
        let Some(frame) = deframer.push(board.link.get()) else {
            continue;
        };
        match &frame {
            Err(_e) => {
                log_warn!(
                    "refused frame #{=u32}: {}",
                    service.stats().bad_frames + 1,
                    _e
                );
            }
            Ok(Message::Config {
                mode: _mode,
                budget_instructions: _b,
                settings: _s,
                ..
            }) => {
                log_info!(
                    "config: mode {=str}, budget {=u32} instructions, u1 limit {=f32} V, u2 limit {=f32} N, observer {=u32}, refused frames so far {=u32}",
                    _mode.name(),
                    if *_b == 0 { BUDGET_INSTRUCTIONS } else { *_b },
                    _s.u1_max_v,
                    _s.u2_max_n,
                    _s.observer,
                    service.stats().bad_frames
                );
            }
            Ok(_) => {}
        }
        if service.handle(frame, &mut board) == Event::Stop {
            let st = *service.stats();
            let uart_overruns = board.link.take_overruns();
            log_info!(
                "stop: {=u32} steps, {=u32} refused frames, {=u32} overruns, max {=u32} instructions, stack peak {=u32} B, uart overruns {=u32}",
                st.steps,
                st.bad_frames,
                st.overruns,
                st.max_step_instructions,
                st.stack_peak_bytes,
                uart_overruns
            );
            hprintln!(
                "fip-firmware: stop after {} steps, {} refused frames, stack peak {} bytes, uart overruns {}",
                st.steps,
                st.bad_frames,
                st.stack_peak_bytes,
                uart_overruns
            );
            debug::exit(debug::EXIT_SUCCESS);
        }
        if service.has_sample() {
            let (overruns, faults) = (service.stats().overruns, service.stats().faults.total());
            service.run_period(&mut board);
            let st = service.stats();
            if st.overruns != overruns {
                log_warn!(
                    "overrun: step {=u32} took {=u32} instructions",
                    st.last_seq,
                    st.max_step_instructions
                );
            }
            if st.faults.total() != faults {
                log_info!(
                    "controller fault counters: {=u32} refused samples",
                    st.faults.total()
                );
            }
        }
    }
}
