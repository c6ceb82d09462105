//! `host-sim watch SERVICE`: a run's live telemetry in the terminal.
//!
//! A dashboard redrawn in place (sparklines of theta, x, y3, u1, u2, ||M||, u_ad1 over the last
//! seconds, the latest values and the link's counters) on a terminal; one `key=value` line per
//! record with `--plain` or when stdout is not a terminal. Ends on `q`, Ctrl-C, the run's end
//! record, or when the publisher vanishes. Exit codes: 0 the run ended or the user quit, 1 no
//! such service within `--wait-s` (or another error), 2 the publisher vanished without an end
//! record, 130 / 143 a signal while waiting for the service.

use crate::sim::interrupt;
use crate::telemetry::view::{plain_line, render, WatchState};
use crate::telemetry::{Poll, TelemetrySubscriber, WATCH_BUFFER};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The telemetry service (`hil` publishes on NAME/telemetry).
    #[arg(default_value = "fip/hil/telemetry")]
    pub service: String,
    /// iceoryx2 file prefix (the run's `--iox-prefix`).
    #[arg(long, default_value = crate::hil::DEFAULT_IOX_PREFIX)]
    pub iox_prefix: String,
    /// Wait this long for the service to appear (s).
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
    /// One line per record (also when stdout is not a terminal).
    #[arg(long)]
    pub plain: bool,
    /// Queue length (records) of this subscriber; a slower reader loses the oldest.
    #[arg(long, default_value_t = WATCH_BUFFER)]
    pub buffer: usize,
    /// Seconds of history the sparklines show (averaged into the cells that fit the width).
    #[arg(long, default_value_t = 5.0)]
    pub history_s: f64,
    /// Dashboard redraws per second.
    #[arg(long, default_value_t = 20.0)]
    pub refresh_hz: f64,
    /// Dashboard width when stdout is not a terminal (with --snapshot).
    #[arg(long, default_value_t = 120)]
    pub width: usize,
    /// Write the last dashboard to FILE at the end (plain text: the screenshot).
    #[arg(long)]
    pub snapshot: Option<PathBuf>,
}

/// The terminal in non-canonical, no-echo mode (keys come one by one, Ctrl-C still signals),
/// on the alternate screen, cursor hidden; restored on drop.
struct RawTerminal {
    saved: libc::termios,
}

impl RawTerminal {
    fn enter() -> Option<Self> {
        // SAFETY: termios is plain data; tcgetattr fills it for fd 0 or fails.
        let mut t: libc::termios = unsafe { core::mem::zeroed() };
        if unsafe { libc::tcgetattr(0, &mut t) } != 0 {
            return None;
        }
        let saved = t;
        t.c_lflag &= !(libc::ICANON | libc::ECHO);
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 0;
        // SAFETY: a valid termios for fd 0.
        if unsafe { libc::tcsetattr(0, libc::TCSANOW, &t) } != 0 {
            return None;
        }
        print!("\x1b[?1049h\x1b[?25l");
        let _ = std::io::stdout().flush();
        Some(Self { saved })
    }

    /// Whether `q` (or Esc) was pressed since the last call.
    fn quit_pressed(&self) -> bool {
        let mut pfd = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, no wait.
        if unsafe { libc::poll(&mut pfd, 1, 0) } <= 0 {
            return false;
        }
        let mut buf = [0u8; 32];
        // SAFETY: reads at most 32 bytes into buf.
        let n = unsafe { libc::read(0, buf.as_mut_ptr().cast(), buf.len()) };
        n > 0
            && buf[..n as usize]
                .iter()
                .any(|&b| b == b'q' || b == b'Q' || b == 27)
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        print!("\x1b[?25h\x1b[?1049l");
        let _ = std::io::stdout().flush();
        // SAFETY: restores the attributes read in `enter`.
        unsafe { libc::tcsetattr(0, libc::TCSANOW, &self.saved) };
    }
}

fn terminal_width() -> Option<usize> {
    // SAFETY: winsize is plain data; TIOCGWINSZ fills it or fails.
    let mut ws: libc::winsize = unsafe { core::mem::zeroed() };
    let rc = unsafe { libc::ioctl(1, libc::TIOCGWINSZ, &mut ws) };
    (rc == 0 && ws.ws_col > 0).then_some(usize::from(ws.ws_col))
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    interrupt::install()?;
    if !(args.wait_s.is_finite() && args.wait_s >= 0.0) {
        anyhow::bail!(
            "--wait-s {} must be a non-negative number of seconds",
            args.wait_s
        );
    }
    if !(args.history_s.is_finite() && args.history_s > 0.0 && args.history_s <= 3600.0) {
        anyhow::bail!("--history-s {} must be in (0, 3600]", args.history_s);
    }
    if !(args.refresh_hz.is_finite() && args.refresh_hz > 0.0) {
        anyhow::bail!("--refresh-hz {} must be positive", args.refresh_hz);
    }
    let plain = args.plain || !std::io::stdout().is_terminal();
    let mut sub = match TelemetrySubscriber::attach(
        &args.service,
        &args.iox_prefix,
        args.buffer,
        Duration::from_secs_f64(args.wait_s),
    ) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("host-sim watch: {e}");
            if let Some(sig) = interrupt::requested() {
                return Ok(ExitCode::from(interrupt::exit_code(sig)));
            }
            return Ok(ExitCode::FAILURE);
        }
    };
    let width = if plain {
        args.width
    } else {
        terminal_width().unwrap_or(args.width)
    }
    .clamp(60, 200);
    // Records of the history at the default rate (the decimation of the stream is only known
    // with its first record; a faster stream shows a shorter span).
    let history = (args.history_s * crate::telemetry::DEFAULT_RATE_HZ).ceil() as usize;
    let mut st = WatchState::new(&args.service, history.max(1));
    let term = if plain || !std::io::stdin().is_terminal() {
        None
    } else {
        RawTerminal::enter()
    };
    let redraw = Duration::from_secs_f64(1.0 / args.refresh_hz);
    let mut last_draw = Instant::now() - redraw;
    let mut dirty = true;
    let stdout = std::io::stdout();
    let code = loop {
        if interrupt::requested().is_some() || term.as_ref().is_some_and(|t| t.quit_pressed()) {
            break 0;
        }
        match sub.poll()? {
            Poll::Record(r, lost) => {
                st.push(r, lost);
                dirty = true;
                if plain {
                    let mut out = stdout.lock();
                    if writeln!(out, "{}", plain_line(&r, lost)).is_err() {
                        break 0; // a closed pipe (`| head`) ends the watch
                    }
                }
                if r.is_end() {
                    break 0;
                }
                continue;
            }
            Poll::PublisherGone => {
                st.publisher_gone = true;
                break 2;
            }
            Poll::Empty => {}
        }
        if !plain && dirty && last_draw.elapsed() >= redraw {
            draw(&st, width);
            last_draw = Instant::now();
            dirty = false;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    drop(term);
    let text = render(&st, width);
    if !plain {
        print!("{text}");
    }
    if let Some(path) = &args.snapshot {
        std::fs::write(path, &text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    eprintln!(
        "host-sim watch: {} records received, {} lost{}",
        st.received,
        st.lost,
        match (&st.end, st.publisher_gone) {
            (Some(e), _) => format!(
                "; the run ended ({})",
                crate::telemetry::view::end_verdict(e)
            ),
            (None, true) => "; the publisher vanished without an end record".into(),
            (None, false) => String::new(),
        }
    );
    Ok(ExitCode::from(code))
}

fn draw(st: &WatchState, width: usize) {
    let text = render(st, width);
    let mut out = std::io::stdout().lock();
    // Home, then each line cleared to its end, then the rest of the screen.
    let _ = write!(out, "\x1b[H");
    for line in text.lines() {
        let _ = write!(out, "{line}\x1b[K\r\n");
    }
    let _ = write!(out, "\x1b[J");
    let _ = out.flush();
}
