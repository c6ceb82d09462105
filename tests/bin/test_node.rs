//! `fip-test-node`: the HIL controller node of `host-sim controller` (the same options, the same
//! serve loop), with faults injected into what it sends, for the fault tests. It is a test
//! binary: the shipped `host-sim` knows none of these options and has no fault branch.
//!
//! The faults act in a [`ControllerPort`] wrapped around the node's seat: each outgoing frame is
//! looked at (a hello answer, a command numbered k) and changed as asked, then sealed again
//! (except for `--corrupt-command-at`, which breaks the seal). `--report-at K` prints
//! `test-node: answered sample K` once command K is out, so a test can wait for the run to be
//! under way instead of sleeping.

use clap::Parser;
use fip_host_sim::hil::controller_node::ControllerPort;
use fip_host_sim::hil::services::{
    reason, CommandFrame, ControllerEndpoint, Frame, SampleFrame, SendFailure, Wake, FLAG_HELLO,
    FLAG_REJECT,
};
use std::process::ExitCode;
use std::time::Instant;

/// What to break, and when (K: the number of the sample a command answers).
#[derive(clap::Args, Debug, Clone, Default)]
struct Faults {
    /// Flip one bit of the command answering sample K after sealing it.
    #[arg(long)]
    corrupt_command_at: Option<u32>,
    /// Answer sample K with the previous command frame again (its number and all).
    #[arg(long)]
    replay_command_at: Option<u32>,
    /// Hang at sample K (or the first one after it this node sees: a realtime node that fell
    /// behind skips samples) without answering, until killed (a crashed-but-alive board).
    #[arg(long)]
    stall_at: Option<u32>,
    /// Answer sample K with u1 = NaN.
    #[arg(long)]
    nan_command_at: Option<u32>,
    /// Answer sample K with u1 = +infinity.
    #[arg(long)]
    infinite_command_at: Option<u32>,
    /// Answer sample K with u1 = 5000 V and u2 = -5000 N (beyond any limit of the rig).
    #[arg(long)]
    over_limit_command_at: Option<u32>,
    /// Answer sample K with a record time one period later than the sample's.
    #[arg(long)]
    wrong_t_us_at: Option<u32>,
    /// Refuse sample K (FLAG_REJECT, reason CORRUPT) although it was good.
    #[arg(long)]
    reject_at: Option<u32>,
    /// Send every frame with a header pid of 0.
    #[arg(long)]
    pid_zero: bool,
    /// Answer every hello with another session than the hello's.
    #[arg(long)]
    wrong_session_hello: bool,
    /// Print `test-node: answered sample K` once the command for sample K is sent.
    #[arg(long)]
    report_at: Vec<u32>,
}

#[derive(Parser, Debug)]
#[command(name = "fip-test-node")]
struct Cli {
    #[command(flatten)]
    node: fip_host_sim::cli::controller::Args,
    #[command(flatten)]
    faults: Faults,
}

/// The node's seat with the faults of [`Faults`] on its way out.
struct Tamper {
    seat: ControllerEndpoint,
    faults: Faults,
    /// The last command frame sent (for the replay).
    last: Option<CommandFrame>,
}

impl Tamper {
    fn at(k: Option<u32>, seq: u32) -> bool {
        k == Some(seq)
    }
}

impl ControllerPort for Tamper {
    fn receive_until(&self, until: Instant) -> Result<Option<SampleFrame>, String> {
        self.seat.receive_until(until)
    }

    fn send(&mut self, frame: CommandFrame) -> Result<(), SendFailure> {
        let f = &self.faults;
        let mut out = frame;
        let h = out.header;
        let hello = h.flags & FLAG_HELLO != 0;
        let command = !hello && h.flags & FLAG_REJECT == 0;
        let seq = h.seq;
        if hello && f.wrong_session_hello {
            out.header.session ^= 0x5a5a;
        }
        if f.pid_zero {
            out.header.pid = 0;
        }
        if command {
            if f.stall_at.is_some_and(|k| seq >= k) {
                eprintln!("test-node: stalling at sample {seq}");
                loop {
                    std::thread::park();
                }
            }
            if let (true, Some(last)) = (Self::at(f.replay_command_at, seq), self.last) {
                out = last;
            }
            if Self::at(f.nan_command_at, seq) {
                out.command.u1_v = f32::NAN;
            }
            if Self::at(f.infinite_command_at, seq) {
                out.command.u1_v = f32::INFINITY;
            }
            if Self::at(f.over_limit_command_at, seq) {
                out.command.u1_v = 5000.0;
                out.command.u2_n = -5000.0;
            }
            if Self::at(f.wrong_t_us_at, seq) {
                out.command.t_us += 2000;
            }
            if Self::at(f.reject_at, seq) {
                out.header.flags |= FLAG_REJECT;
                out.header.reason = reason::CORRUPT;
            }
        }
        out.seal();
        if command && Self::at(f.corrupt_command_at, seq) {
            out.command.u1_v = f32::from_bits(out.command.u1_v.to_bits() ^ 1);
        }
        let sent = self.seat.send(out);
        if command {
            self.last = Some(out);
            if sent.is_ok() && f.report_at.contains(&seq) {
                eprintln!("test-node: answered sample {seq}");
            }
        }
        sent
    }

    fn set_wake(&mut self, wake: Wake) {
        self.seat.set_wake(wake);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let faults = cli.faults.clone();
    match fip_host_sim::cli::controller::run_with_port(cli.node, |seat| Tamper {
        seat,
        faults,
        last: None,
    }) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fip-test-node: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
