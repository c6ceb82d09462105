//! QEMU running the image: `qemu-system-arm -machine mps2-an386 -cpu cortex-m4` (or
//! `-machine netduinoplus2`, the STM32F405) with `-icount shift=0,sleep=off` (virtual time counts
//! instructions, 1 ns each; idle time is skipped) unless a real-time run asks for none,
//! semihosting for start-up and exit, the first UART (mps2 UART0, STM32 USART1) on a TCP socket
//! to this process (the link) and the second into a file (the defmt log).
//!
//! The host listens on an ephemeral port of 127.0.0.1 and QEMU connects as a client at start-up,
//! so there is no port race. The child is killed when [`Qemu`] is dropped unasked.

use anyhow::{bail, Context};
use std::fs::File;
use std::io::Read;
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The QEMU binary.
pub const QEMU: &str = "qemu-system-arm";

/// The emulated boards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Machine {
    /// mps2-an386 (Cortex-M4F, CMSDK UART; no control timer): the instruction-metering image.
    #[default]
    Mps2An386,
    /// netduinoplus2 (STM32F405): the RTIC image on its own 500 Hz TIM2.
    Stm32f405,
}

impl Machine {
    /// The `--board` name.
    pub fn name(self) -> &'static str {
        match self {
            Machine::Mps2An386 => "mps2-an386",
            Machine::Stm32f405 => "stm32f405",
        }
    }
}

/// How QEMU keeps virtual time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// `-icount shift=0,sleep=off`: one instruction is 1 ns, idle time is skipped
    /// (deterministic).
    Icount,
    /// `-icount shift=0,sleep=on`: one instruction is 1 ns while the guest runs, and its idle
    /// time passes at the host's pace (instruction counts stay deterministic; the number of
    /// idle timer ticks between two host frames does not).
    IcountSleep,
    /// No icount: virtual time follows the host's clock (real-time runs).
    Host,
}

/// The machine options of every run of an image on `machine`.
pub fn machine_args_for(machine: Machine, clock: Clock) -> Vec<String> {
    let mut a: Vec<String> = match machine {
        Machine::Mps2An386 => ["-machine", "mps2-an386", "-cpu", "cortex-m4"].as_slice(),
        Machine::Stm32f405 => ["-machine", "netduinoplus2"].as_slice(),
    }
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(
        [
            "-semihosting-config",
            "enable=on,target=native",
            "-nographic",
        ]
        .map(String::from),
    );
    match clock {
        Clock::Icount => a.extend(["-icount".into(), "shift=0,sleep=off".into()]),
        Clock::IcountSleep => a.extend(["-icount".into(), "shift=0,sleep=on".into()]),
        Clock::Host => {}
    }
    a
}

/// The machine options of the mps2-an386 image under icount (monitor off).
pub fn machine_args() -> Vec<String> {
    let mut a = machine_args_for(Machine::Mps2An386, Clock::Icount);
    a.extend(["-monitor".into(), "none".into()]);
    a
}

/// A QEMU process running an image.
pub struct Qemu {
    child: Option<Child>,
    /// Semihosting output and QEMU's own messages (stdout and stderr).
    pub console_path: PathBuf,
    /// Raw defmt bytes from UART1.
    pub defmt_path: PathBuf,
}

impl Qemu {
    /// Starts `elf` with the link on a socket; returns QEMU and the connected link.
    /// `files` is the directory for the console and defmt files.
    pub fn start_with_link(
        elf: &Path,
        files: &Path,
        connect_timeout: Duration,
    ) -> anyhow::Result<(Self, TcpStream)> {
        Self::start_on(
            Machine::Mps2An386,
            Clock::Icount,
            elf,
            files,
            connect_timeout,
            &[],
        )
    }

    /// As [`Qemu::start_with_link`] on `machine` with `clock`; `extra` goes to QEMU as it is
    /// (e.g. a `-monitor` socket).
    pub fn start_on(
        machine: Machine,
        clock: Clock,
        elf: &Path,
        files: &Path,
        connect_timeout: Duration,
        extra: &[String],
    ) -> anyhow::Result<(Self, TcpStream)> {
        std::fs::create_dir_all(files).with_context(|| format!("creating {}", files.display()))?;
        let listener = TcpListener::bind("127.0.0.1:0").context("binding the link socket")?;
        let port = listener.local_addr()?.port();
        let defmt_path = files.join("defmt.bin");
        let mut args = machine_args_for(machine, clock);
        if !extra.iter().any(|a| a == "-monitor") {
            args.extend(["-monitor".into(), "none".into()]);
        }
        args.extend(extra.iter().cloned());
        args.extend([
            "-chardev".into(),
            format!("socket,id=link,host=127.0.0.1,port={port},nodelay=on"),
            "-serial".into(),
            "chardev:link".into(),
            "-serial".into(),
            format!("file:{}", defmt_path.display()),
        ]);
        let mut qemu = Self::spawn(elf, &args, files.join("qemu-console.txt"), defmt_path)?;
        listener.set_nonblocking(true)?;
        let deadline = Instant::now() + connect_timeout;
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if let Some(status) = qemu.try_status()? {
                        bail!(
                            "QEMU exited ({status}) before connecting the link:\n{}",
                            qemu.console()
                        );
                    }
                    if Instant::now() > deadline {
                        bail!("QEMU did not connect the link within {connect_timeout:?}");
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(e).context("accepting the link"),
            }
        };
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        Ok((qemu, stream))
    }

    /// Starts `elf` with no link (UARTs unconnected), e.g. for an image that exits by itself.
    pub fn start_alone(elf: &Path, files: &Path) -> anyhow::Result<Self> {
        Self::start_alone_on(Machine::Mps2An386, elf, files, &[])
    }

    /// As [`Qemu::start_alone`] on `machine` (icount), `extra` to QEMU as it is.
    pub fn start_alone_on(
        machine: Machine,
        elf: &Path,
        files: &Path,
        extra: &[String],
    ) -> anyhow::Result<Self> {
        std::fs::create_dir_all(files)?;
        let mut args = machine_args_for(machine, Clock::Icount);
        if !extra.iter().any(|a| a == "-monitor") {
            args.extend(["-monitor".into(), "none".into()]);
        }
        args.extend(extra.iter().cloned());
        args.extend(["-serial".into(), "null".into()]);
        Self::spawn(
            elf,
            &args,
            files.join("qemu-console.txt"),
            files.join("defmt.bin"),
        )
    }

    fn spawn(
        elf: &Path,
        args: &[String],
        console_path: PathBuf,
        defmt_path: PathBuf,
    ) -> anyhow::Result<Self> {
        let console = File::create(&console_path)
            .with_context(|| format!("creating {}", console_path.display()))?;
        let child = Command::new(QEMU)
            .args(args)
            .arg("-kernel")
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(console.try_clone()?)
            .stderr(console)
            .spawn()
            .with_context(|| {
                format!("starting {QEMU} (install the Debian package qemu-system-arm)")
            })?;
        Ok(Self {
            child: Some(child),
            console_path,
            defmt_path,
        })
    }

    fn try_status(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        match self.child.as_mut() {
            Some(c) => Ok(c.try_wait()?),
            None => bail!("QEMU was already waited for"),
        }
    }

    /// Waits for QEMU to exit by itself; kills it after `timeout` and says so.
    pub fn wait(&mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.try_status()? {
                self.child = None;
                return Ok(status);
            }
            if Instant::now() > deadline {
                self.kill();
                bail!("QEMU did not exit within {timeout:?}: killed");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Puts every thread of QEMU (as they are now) under `SCHED_FIFO` at `priority` and, with
    /// `cpu`, on that CPU only; returns how many. Needs CAP_SYS_NICE.
    pub fn set_fifo(&self, priority: i32, cpu: Option<usize>) -> anyhow::Result<usize> {
        let Some(child) = self.child.as_ref() else {
            bail!("QEMU is not running");
        };
        let dir = format!("/proc/{}/task", child.id());
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).with_context(|| format!("listing {dir}"))? {
            let tid: libc::pid_t = match entry?.file_name().to_string_lossy().parse() {
                Ok(t) => t,
                Err(_) => continue,
            };
            if let Some(cpu) = cpu {
                // SAFETY: plain data; CPU_SET is given an index below CPU_SETSIZE.
                let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
                unsafe { libc::CPU_SET(cpu.min(libc::CPU_SETSIZE as usize - 1), &mut set) };
                // SAFETY: valid pointer and size; tid names a thread of our child.
                if unsafe { libc::sched_setaffinity(tid, size_of::<libc::cpu_set_t>(), &set) } != 0
                {
                    return Err(std::io::Error::last_os_error())
                        .with_context(|| format!("pinning QEMU thread {tid} to CPU {cpu}"));
                }
            }
            let param = libc::sched_param {
                sched_priority: priority,
            };
            // SAFETY: valid pointer; tid names a thread of our child.
            if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
                return Err(std::io::Error::last_os_error())
                    .with_context(|| format!("SCHED_FIFO for QEMU thread {tid}"));
            }
            n += 1;
        }
        Ok(n)
    }

    /// QEMU's process id (while it runs).
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Kills QEMU (if it still runs) and reaps it.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// What QEMU printed so far (semihosting and its own messages).
    pub fn console(&self) -> String {
        let mut s = String::new();
        if let Ok(mut f) = File::open(&self.console_path) {
            let _ = f.read_to_string(&mut s);
        }
        s
    }

    /// The defmt bytes written so far.
    pub fn defmt_bytes(&self) -> Vec<u8> {
        std::fs::read(&self.defmt_path).unwrap_or_default()
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        self.kill();
    }
}
