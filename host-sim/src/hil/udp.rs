//! The UDP loopback twin of the iceoryx2 link, for the benchmark: the same frames, the same
//! checks, the same wake-up strategy ([`Wake::BusyPoll`]: non-blocking socket polled in a spin
//! loop; [`Wake::Event`]: blocking `recv`, woken by the kernel).

use super::services::{
    CommandFrame, Frame, FrameHeader, Poller, SampleFrame, Wake, FLAG_END, FLAG_WAKE_EVENT,
};
use crate::sim::link::{ControllerLink, LinkError};
use fip_shared::{ActuatorCommand, SensorSample};
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Longest wait for one datagram.
pub const RECV_TIMEOUT: Duration = Duration::from_secs(1);

fn socket(bind: &str, wake: Wake) -> anyhow::Result<UdpSocket> {
    let s = UdpSocket::bind(bind).map_err(|e| anyhow::anyhow!("udp bind {bind}: {e}"))?;
    match wake {
        Wake::BusyPoll => s.set_nonblocking(true)?,
        Wake::Event => s.set_read_timeout(Some(RECV_TIMEOUT))?,
    }
    Ok(s)
}

/// Receives one datagram into `buf`, spinning or blocking, until `until`.
fn recv(s: &UdpSocket, buf: &mut [u8], wake: Wake, until: Instant) -> std::io::Result<usize> {
    let mut poller = Poller::new();
    loop {
        match s.recv(buf) {
            Ok(n) => return Ok(n),
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {
                let more = match wake {
                    Wake::BusyPoll => poller.idle(until),
                    Wake::Event => Instant::now() < until,
                };
                if !more {
                    return Err(ErrorKind::TimedOut.into());
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// The plant's end over UDP.
pub struct UdpLink {
    socket: UdpSocket,
    wake: Wake,
    buf: [u8; 256],
}

impl UdpLink {
    /// A socket on 127.0.0.1 (ephemeral port) to hand to the echo node as `--udp-peer`.
    pub fn bind(wake: Wake) -> anyhow::Result<Self> {
        Ok(Self {
            socket: socket("127.0.0.1:0", wake)?,
            wake,
            buf: [0; 256],
        })
    }

    /// Our address.
    pub fn local_addr(&self) -> anyhow::Result<SocketAddr> {
        Ok(self.socket.local_addr()?)
    }

    /// Waits for the echo node's hello datagram and connects to its address.
    pub fn accept(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let until = Instant::now() + timeout;
        loop {
            match self.socket.recv_from(&mut self.buf) {
                Ok((_, peer)) => {
                    self.socket.connect(peer)?;
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {
                    if Instant::now() >= until {
                        anyhow::bail!("the UDP echo node did not say hello within {timeout:?}");
                    }
                    std::thread::sleep(Duration::from_micros(100));
                }
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Tells the echo node to exit.
    pub fn end(&self) {
        let mut f = SampleFrame::default();
        f.header.flags = FLAG_END;
        f.seal();
        let _ = self.socket.send(f.as_bytes());
    }
}

impl ControllerLink for UdpLink {
    fn exchange(&mut self, sample: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        let mut f = SampleFrame {
            spec: Default::default(),
            header: FrameHeader {
                seq: sample.seq,
                flags: if self.wake == Wake::Event {
                    FLAG_WAKE_EVENT
                } else {
                    0
                },
                ..FrameHeader::default()
            },
            sample: *sample,
        };
        f.seal();
        self.socket
            .send(f.as_bytes())
            .map_err(|e| LinkError::Disconnected(format!("udp send: {e}")))?;
        let until = Instant::now() + RECV_TIMEOUT;
        let n = recv(&self.socket, &mut self.buf, self.wake, until).map_err(|e| {
            if e.kind() == ErrorKind::TimedOut {
                LinkError::Timeout { seq: sample.seq }
            } else {
                LinkError::Disconnected(format!("udp recv: {e}"))
            }
        })?;
        let c = CommandFrame::from_bytes(&self.buf[..n])
            .filter(Frame::verify)
            .ok_or_else(|| LinkError::Protocol(format!("corrupt UDP command ({n} bytes)")))?;
        if c.header.seq != sample.seq {
            return Err(LinkError::Protocol(format!(
                "UDP command {} answers sample {}",
                c.header.seq, sample.seq
            )));
        }
        Ok(c.command)
    }
}

impl Drop for UdpLink {
    fn drop(&mut self) {
        self.end();
    }
}

/// The echo node over UDP: say hello to `peer`, then answer each sample with its seq/time until
/// the end frame (or a second of silence).
pub fn serve_echo(peer: &str, wake: Wake) -> anyhow::Result<()> {
    let s = socket("127.0.0.1:0", wake)?;
    s.connect(peer)
        .map_err(|e| anyhow::anyhow!("udp connect {peer}: {e}"))?;
    s.send(b"hello")?;
    let mut buf = [0u8; 256];
    loop {
        let until = Instant::now() + RECV_TIMEOUT;
        let n = match recv(&s, &mut buf, wake, until) {
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::TimedOut => anyhow::bail!("udp echo: plant silent"),
            // The plant's socket is closed (ICMP port unreachable): done.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => return Ok(()),
            Err(e) => return Err(e.into()),
        };
        let Some(f) = SampleFrame::from_bytes(&buf[..n]).filter(Frame::verify) else {
            anyhow::bail!("udp echo: corrupt sample ({n} bytes)");
        };
        if f.header.flags & FLAG_END != 0 {
            return Ok(());
        }
        let mut c = CommandFrame {
            spec: Default::default(),
            header: FrameHeader {
                seq: f.header.seq,
                ..FrameHeader::default()
            },
            command: ActuatorCommand {
                seq: f.sample.seq,
                t_us: f.sample.t_us,
                ..ActuatorCommand::default()
            },
        };
        c.seal();
        s.send(c.as_bytes())?;
    }
}
