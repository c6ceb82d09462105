//! The STM32F405 application: RTIC 2, the controller on its own 500 Hz timer.
//!
//! - `usart1` (hardware task, USART1 RXNE, priority 2): assembles bytes into frames, queues
//!   each decoded frame (a heapless `spsc::Queue`) for the control task and pends it.
//! - `tick` (hardware task, TIM2 update, priority 1): drains the queue into the link service
//!   (its frames out go in one DMA transfer at the end of each invocation, on silicon);
//!   at a timer update (a tick) it runs the period (`fip_firmware::service`: lockstep,
//!   free-running or target-paced, the host-silence rule in all), drives the outputs, notes an
//!   overrun when the next update arrived meanwhile, and feeds the watchdog last: only a tick
//!   that completed its period feeds it, so a tick task that stops, or an interrupt that spins
//!   above it, ends in a watchdog reset. Pended by a frame, it lets the service step at once
//!   on a new sample (lockstep and target-paced; nothing free-running).
//! - `idle`: WFI.
//!
//! The `rig` build reads the encoders and the accelerometer at each tick of a configured run
//! (`hw/sensors.rs`): that reading is the period's sample (`Board::sensors`), and it goes to the
//! host before the command; the host only configures the board and logs.
//!
//! The service (with the controller, its state and its coefficients) is the timer task's local
//! resource, in static memory; nothing else touches it. The queue's two ends are the only
//! things the tasks share (lock-free). On the host this file builds to a stub.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

/// `defmt::info!` into the RTT buffer with the feature `defmt`, nothing without.
#[cfg(target_os = "none")]
macro_rules! log_info {
    ($($t:tt)*) => {
        #[cfg(feature = "defmt")]
        defmt::info!($($t)*);
    };
}

/// `defmt::warn!` with the feature `defmt`, nothing without.
#[cfg(target_os = "none")]
macro_rules! log_warn {
    ($($t:tt)*) => {
        #[cfg(feature = "defmt")]
        defmt::warn!($($t)*);
    };
}

// The global logger: defmt frames into an RTT up-buffer a probe reads.
#[cfg(all(target_os = "none", feature = "defmt"))]
use defmt_rtt as _;

#[cfg(target_os = "none")]
#[rtic::app(device = stm32f4::stm32f405, peripherals = true)]
mod app {
    use fip_board_stm32f405::{build, clocks, gpio, link, outputs, stack, timers, watchdog};
    use fip_firmware::service::{Board, Event, Service};
    use fip_firmware::ControllerMode;
    use fip_shared::frame::{self, board, Deframer, FrameError, Hello, LinkMode, Message};
    use fip_shared::frame::{OutputFullScale, MAX_FRAME};
    use heapless::spsc::{Consumer, Producer, Queue};

    /// Frames between the receive interrupt and the control task.
    type Item = Result<Message, FrameError>;
    /// Queue depth: a period brings one sample (plus a request now and then).
    const QUEUE: usize = 8;
    /// The budget of one step: the 2 ms period at 168 MHz.
    const BUDGET: u32 = clocks::SYSCLK_HZ / fip_shared::SAMPLE_RATE_HZ;

    /// What the service needs from this board.
    pub struct Stm32 {
        tx: link::LinkTx,
        clock: timers::Clock,
        meter: timers::Meter,
        #[cfg(feature = "rig")]
        sensors: fip_firmware::sensors::HardwareSamples<fip_board_stm32f405::sensors::RigSensors>,
    }

    impl Board for Stm32 {
        fn measure(&mut self, f: &mut dyn FnMut()) -> u32 {
            self.meter.measure(&self.clock, f)
        }
        fn send(&mut self, msg: &Message) {
            let mut out = [0u8; MAX_FRAME];
            let n = frame::encode(msg, &mut out);
            self.tx.write_all(out.get(..n).unwrap_or(&[]));
        }
        fn stack_peak_bytes(&mut self) -> u32 {
            stack::peak_bytes()
        }
        fn tx_dropped(&self) -> u32 {
            self.tx.dropped()
        }
        #[cfg(feature = "rig")]
        fn sensors(&mut self) -> Option<&mut dyn fip_firmware::sensors::SensorSource> {
            Some(&mut self.sensors)
        }
    }

    #[shared]
    struct Shared {}

    #[local]
    struct Local {
        rx: link::Link,
        deframer: Deframer,
        producer: Producer<'static, Item>,
        consumer: Consumer<'static, Item>,
        service: Service,
        board: Stm32,
        tick: timers::Tick,
        outputs: outputs::Outputs,
        watchdog: watchdog::Watchdog,
        overran: bool,
    }

    #[init(local = [
        queue: Queue<Item, QUEUE> = Queue::new(),
        tx_buffers: link::TxBuffers = [[0; link::TX_BUFFER_BYTES]; 2],
    ])]
    fn init(cx: init::Context) -> (Shared, Local) {
        stack::paint();
        let _ = build::mark();
        let mut dp = cx.device;
        let reset_cause = clocks::take_reset_cause(&dp.RCC);
        // The watchdog first: it guards the clock set-up's waits too.
        let watchdog = watchdog::Watchdog::arm(dp.IWDG, &dp.DBGMCU);
        let clock_source = clocks::setup(&dp.RCC, &dp.FLASH, &dp.PWR);
        let pins = gpio::Pins::take(dp.GPIOA, dp.GPIOB, dp.GPIOC, &mut dp.RCC);
        let outputs = outputs::Outputs::new(dp.TIM3, dp.TIM4, pins.outputs);
        let rx = link::Link::new(dp.USART1, pins.link);
        let clock = timers::Clock::start(dp.TIM5);
        #[cfg(feature = "qemu")]
        let meter = timers::Meter::new(&clock);
        #[cfg(not(feature = "qemu"))]
        let meter = timers::Meter::new(cx.core.DCB, cx.core.DWT);
        let mut board = Stm32 {
            tx: link::LinkTx::new(dp.DMA2, cx.local.tx_buffers, &dp.RCC),
            clock,
            meter,
            #[cfg(feature = "rig")]
            sensors: fip_firmware::sensors::HardwareSamples::new(
                fip_board_stm32f405::sensors::RigSensors::new(
                    dp.TIM8,
                    dp.TIM1,
                    dp.ADC1,
                    &dp.ADC_COMMON,
                    &mut dp.RCC,
                    pins.sensors,
                ),
            ),
        };
        #[cfg(not(feature = "rig"))]
        let board_id = board::STM32F405;
        #[cfg(feature = "rig")]
        let board_id = board::STM32F405_RIG;
        let hello = Hello {
            board: board_id,
            uart_baud: link::BAUD,
            full_scale: OutputFullScale {
                u1_v: outputs::U1_FULL_SCALE_V,
                u2_n: outputs::U2_FULL_SCALE_N,
            },
            reset_cause,
            clock: clock_source,
        };
        // The controller limited to the output stage's full scale until the host configures it.
        let service = Service::new(
            ControllerMode::default(),
            hello,
            BUDGET,
            stack::PAINTED_BYTES,
        );
        let (producer, consumer) = cx.local.queue.split();
        #[cfg(feature = "semihosting")]
        cortex_m_semihosting::hprintln!("fip-stm32f405: start; link on USART1");
        log_info!(
            "fip-stm32f405: start; board {=u32}, reset cause {=u32:#x}, clock source {=u32}",
            board_id,
            reset_cause,
            clock_source
        );
        service.say_hello(&mut board);
        board.tx.flush();
        let tick = timers::Tick::start(dp.TIM2);
        (
            Shared {},
            Local {
                rx,
                deframer: Deframer::new(),
                producer,
                consumer,
                service,
                board,
                tick,
                outputs,
                watchdog,
                overran: false,
            },
        )
    }

    #[idle]
    fn idle(_: idle::Context) -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// One received byte; a complete frame goes to the queue (a full queue loses it, and the
    /// service counts it as refused through the `Err` that takes its place when there is room).
    #[task(binds = USART1, priority = 2, local = [rx, deframer, producer, lost: u32 = 0])]
    fn usart1(cx: usart1::Context) {
        while let Some(byte) = cx.local.rx.read() {
            let item = match byte {
                Ok(b) => match cx.local.deframer.push(b) {
                    Some(item) => item,
                    None => continue,
                },
                // An overrun lost a byte: the frame in progress is broken anyway.
                Err(()) => Err(FrameError::Cobs),
            };
            if *cx.local.lost > 0 && cx.local.producer.enqueue(Err(FrameError::TooLong)).is_ok() {
                *cx.local.lost -= 1;
            }
            if cx.local.producer.enqueue(item).is_err() {
                *cx.local.lost += 1;
            }
            // The control task takes the frame now (a target-paced sample is stepped at once).
            cortex_m::peripheral::NVIC::pend(stm32f4::stm32f405::Interrupt::TIM2);
        }
    }

    /// The 500 Hz control period.
    #[task(binds = TIM2, priority = 1, local = [consumer, service, board, tick, outputs, watchdog, overran])]
    fn tick(cx: tick::Context) {
        let l = cx.local;
        // Entered for a timer update (a tick), or pended by the receive interrupt for a frame.
        let is_tick = l.tick.update_pending();
        if is_tick {
            l.tick.acknowledge();
        }
        let now = l.board.clock.now_ns();
        while let Some(item) = l.consumer.dequeue() {
            let refused_before = l.service.stats().config_refused;
            let event = l.service.handle(item, l.board);
            if event != Event::None {
                // A new run, or the end of one: both outputs at zero.
                l.outputs.set(0.0, 0.0);
            }
            if event == Event::Configured {
                if l.service.stats().config_refused != refused_before {
                    log_warn!("configuration refused: the one in force stays");
                } else {
                    log_info!("run configured");
                }
            }
            if event == Event::Stop {
                let _st = l.service.stats();
                log_info!(
                    "stop after {=u32} steps, {=u32} ticks, {=u32} stale, {=u32} overruns, {=u32} refused frames",
                    _st.steps,
                    _st.ticks,
                    _st.stale,
                    _st.overruns,
                    _st.bad_frames
                );
            }
            if event == Event::Stop {
                #[cfg(feature = "semihosting")]
                {
                    let st = l.service.stats();
                    cortex_m_semihosting::hprintln!(
                        "fip-stm32f405: stop after {} steps, {} ticks, {} stale, {} overruns, {} refused frames, stack peak {} bytes",
                        st.steps,
                        st.ticks,
                        st.stale,
                        st.overruns,
                        st.bad_frames,
                        st.stack_peak_bytes
                    );
                    cortex_m_semihosting::debug::exit(cortex_m_semihosting::debug::EXIT_SUCCESS);
                }
            }
        }
        if !is_tick {
            if let Some(cmd) = l.service.on_frames(now, l.board) {
                l.outputs.set(cmd.u1_v, cmd.u2_n);
                // Target-paced: a step that ran into the next tick (in lockstep a step may
                // straddle a tick by design: the host sets the pace).
                if l.service.link_mode() == LinkMode::TargetPaced {
                    *l.overran |= l.tick.overran();
                }
            }
            l.board.tx.flush();
            return;
        }
        let lost_before = l.service.stats().host_lost;
        if let Some(cmd) = l.service.tick(now, *l.overran, l.board) {
            l.outputs.set(cmd.u1_v, cmd.u2_n);
        }
        if l.service.stats().host_lost != lost_before {
            log_warn!(
                "host silent for {=u32} ticks: both outputs at zero",
                l.service.stats().host_lost_after_ticks
            );
        }
        l.board.tx.flush();
        *l.overran = l.tick.overran();
        // Last: the period is complete.
        l.watchdog.feed();
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("fip-stm32f405 is the STM32F405 image: build it for thumbv7em-none-eabihf");
    std::process::exit(2);
}
