//! Termination requests (SIGINT, SIGTERM) as a flag the loops poll, so that a run stopped by a
//! signal ends like a run that reached its end: rows so far written, summary saying
//! `"interrupted": true`, the controller ended, shared memory removed, then exit 128 + signal
//! (130 for SIGINT, 143 for SIGTERM).
//!
//! The handlers come from `signal-hook` (async-signal-safe: they only store the signal number).
//! iceoryx2's own handler is left off (`SignalHandlingMode::Disabled` on every node, see
//! [`crate::hil::services::create_node`]): it is installed lazily on the first `Node::wait`,
//! only reports "a termination was requested" (not which signal) and clears it when read.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

static LAST: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// Installs the SIGINT and SIGTERM handlers (once per process; later calls do nothing).
pub fn install() -> std::io::Result<()> {
    if LAST.get().is_some() {
        return Ok(());
    }
    let flag = Arc::new(AtomicUsize::new(0));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_usize(sig, Arc::clone(&flag), sig as usize)?;
    }
    let _ = LAST.set(flag);
    Ok(())
}

/// The termination signal received, if any (the last one when several came).
pub fn requested() -> Option<i32> {
    match LAST.get()?.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s as i32),
    }
}

/// The conventional exit code of a process ended by `signal` (128 + its number).
pub fn exit_code(signal: i32) -> u8 {
    (128 + signal).clamp(0, 255) as u8
}

/// The signal's name (`SIGINT`, `SIGTERM`, else its number).
pub fn name(signal: i32) -> String {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT".into(),
        signal_hook::consts::SIGTERM => "SIGTERM".into(),
        s => format!("signal {s}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_follow_the_shell_convention() {
        assert_eq!(exit_code(signal_hook::consts::SIGINT), 130);
        assert_eq!(exit_code(signal_hook::consts::SIGTERM), 143);
    }
}
