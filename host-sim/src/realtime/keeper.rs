//! Keeping a real-time run's CPUs from idling: one spinning thread per CPU at the lowest
//! priority there is (`SCHED_IDLE`), for the length of the run.
//!
//! Why: in a VM, a guest CPU with nothing to run halts, and the hypervisor takes the vCPU back;
//! when the next period's timer or frame wakes it, the vCPU has to be scheduled again on the
//! host, and on a busy host that takes milliseconds (measured: 12.7 s of steal in a 20 s
//! realtime HIL run whose plant and controller slept between periods, about 0 beside two busy
//! loops). A keeper spins in that idle time, so the vCPU never halts; any other thread that
//! becomes runnable, SCHED_FIFO or SCHED_OTHER at any nice level (QEMU's among them),
//! preempts a `SCHED_IDLE` thread at once, so the keepers take only time nobody else wants.

use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Spinning lowest-priority threads, one per CPU given; stopped and joined on drop.
pub struct CpuKeepers {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    cpus: Vec<usize>,
}

/// Puts the calling thread under `SCHED_IDLE` (below every nice level; no privilege needed).
pub fn set_idle_priority() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid pointer; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

impl CpuKeepers {
    /// One keeper on each of `cpus`, pinned there, under `SCHED_IDLE`.
    pub fn start(cpus: &[usize]) -> std::io::Result<Self> {
        // Built up as the keepers start: a failure drops (stops) the ones already running.
        let mut keepers = Self {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::with_capacity(cpus.len()),
            cpus: Vec::with_capacity(cpus.len()),
        };
        for &cpu in cpus {
            let stop = keepers.stop.clone();
            let (tx, rx) = std::sync::mpsc::channel();
            let t = std::thread::Builder::new()
                .name(format!("cpu-keeper-{cpu}"))
                .spawn(move || {
                    let set = crate::realtime::affinity::pin_forever(cpu)
                        .and_then(|_| set_idle_priority());
                    let ok = set.is_ok();
                    let _ = tx.send(set);
                    if !ok {
                        return;
                    }
                    while !stop.load(Ordering::Relaxed) {
                        core::hint::spin_loop();
                    }
                })?;
            match rx.recv() {
                Ok(Ok(())) => {
                    keepers.threads.push(t);
                    keepers.cpus.push(cpu);
                }
                Ok(Err(e)) => {
                    let _ = t.join();
                    return Err(std::io::Error::new(
                        e.kind(),
                        format!("a CPU keeper on CPU {cpu}: {e}"),
                    ));
                }
                Err(_) => {
                    let _ = t.join();
                    return Err(std::io::Error::other(format!(
                        "the CPU keeper on CPU {cpu} did not start"
                    )));
                }
            }
        }
        Ok(keepers)
    }

    /// The CPUs kept busy.
    pub fn cpus(&self) -> &[usize] {
        &self.cpus
    }
}

/// Keeps `cpus` busy for a real-time run when `wanted`: the keepers (`None` when not wanted or
/// when they could not start; then a warning is printed and the run goes on without) and
/// summary.json's `cpu_keepers` (the CPUs kept, or why none).
pub fn for_run(wanted: bool, cpus: &[usize]) -> (Option<CpuKeepers>, Value) {
    if !wanted {
        return (
            None,
            json!({ "cpus": null, "off": "asked not to (--no-keep-cpus)" }),
        );
    }
    match CpuKeepers::start(cpus) {
        Ok(k) => {
            let v = json!({ "cpus": k.cpus() });
            (Some(k), v)
        }
        Err(e) => {
            eprintln!(
                "host-sim: warning: the CPUs of this run are not kept busy ({e}); an idle vCPU \
                 halts between periods and may come back late"
            );
            (None, json!({ "cpus": null, "error": e.to_string() }))
        }
    }
}

impl Drop for CpuKeepers {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keepers_spin_at_the_lowest_priority_and_stop_on_drop() {
        let cpus = crate::realtime::affinity::allowed_cpus();
        let k = CpuKeepers::start(&cpus).expect("keepers");
        assert_eq!(k.cpus(), cpus.as_slice());
        // Each keeper is a thread of this process under SCHED_IDLE.
        assert_eq!(idle_threads(), cpus.len());
        drop(k);
        // A joined thread can stay listed in /proc, with its policy, while the kernel finishes
        // its exit (the join returns when its tid is cleared): wait for it to go. The deadline
        // only catches a keeper that never stops.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while idle_threads() != 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "{} SCHED_IDLE threads 10 s after the keepers were dropped",
                idle_threads()
            );
            std::thread::yield_now();
        }
    }

    /// Threads of this process under `SCHED_IDLE`.
    fn idle_threads() -> usize {
        std::fs::read_dir("/proc/self/task")
            .unwrap()
            .flatten()
            .filter(|t| {
                let tid: libc::pid_t = t.file_name().to_string_lossy().parse().unwrap();
                // SAFETY: tid is a thread of this process (or gone: -1).
                unsafe { libc::sched_getscheduler(tid) == libc::SCHED_IDLE }
            })
            .count()
    }
}
