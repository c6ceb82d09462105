//! Pinning the two sides of a busy-polled lockstep link to different cores, and real-time
//! scheduling for realtime runs.
//!
//! Two spinning processes that the scheduler puts on the same core take turns a time slice at
//! a time: measured on the 2-core build VM under load, unpinned link-only lockstep runs gave
//! 342, 267 and 12x real time, pinned ones 321, 345 and 315x (50 000 samples each).

use std::io;

fn current_mask() -> io::Result<libc::cpu_set_t> {
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: valid pointer and size; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(set)
}

fn set_mask(set: &libc::cpu_set_t) -> io::Result<()> {
    // SAFETY: valid pointer and size; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), set) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The CPUs this thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    let Ok(set) = current_mask() else {
        return Vec::new();
    };
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: cpu < CPU_SETSIZE.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect()
}

/// Two different allowed CPUs (plant, controller), if there are two.
pub fn pair() -> Option<(usize, usize)> {
    let cpus = allowed_cpus();
    (cpus.len() >= 2).then(|| (cpus[0], cpus[1]))
}

/// Runs the calling thread on `cpu` only (for good).
pub fn pin_forever(cpu: usize) -> io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("cpu {cpu}"),
        ));
    }
    // SAFETY: plain data; cpu checked above.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut set) };
    set_mask(&set)
}

/// Runs the calling thread under `SCHED_FIFO` at `priority` (1-99; needs CAP_SYS_NICE).
///
/// Only for sides that block between frames (event wake-ups): a spinning FIFO thread would
/// keep its core from every normal task. Measured, realtime link-only 10 s runs on the loaded
/// 2-core VM: 179 deadline misses of 5000 and release lateness p99 3.4 ms without, 3 misses and
/// p99 0.1 us with priority 20 on both sides.
pub fn set_fifo(priority: i32) -> io::Result<()> {
    if !(1..=99).contains(&priority) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("priority {priority} not in 1..=99"),
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: valid pointer; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Locks the process's memory, present and future (`mlockall(MCL_CURRENT | MCL_FUTURE)`), so
/// that no page fault (first touch of a page, or one swapped out) lands in a realtime period.
pub fn lock_memory() -> io::Result<()> {
    // SAFETY: no pointers; affects only this process.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The calling thread pinned to one CPU until this is dropped (then its mask is restored).
pub struct Pin {
    saved: libc::cpu_set_t,
    /// The CPU.
    pub cpu: usize,
}

impl Pin {
    /// Pins the calling thread to `cpu`.
    pub fn to(cpu: usize) -> io::Result<Self> {
        let saved = current_mask()?;
        pin_forever(cpu)?;
        Ok(Self { saved, cpu })
    }
}

impl Drop for Pin {
    fn drop(&mut self) {
        let _ = set_mask(&self.saved);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pin_and_restore() {
        let before = allowed_cpus();
        assert!(!before.is_empty());
        {
            let _p = Pin::to(before[0]).unwrap();
            assert_eq!(allowed_cpus(), vec![before[0]]);
        }
        assert_eq!(allowed_cpus(), before);
        assert!(pin_forever(1 << 20).is_err());
    }
}
