//! The plant side's hello: waiting for a controller to attach, saying hello and judging its
//! answer, the handshake that opens (or reopens) a session.

use super::*;

impl HilLink {
    pub(super) fn wait_for_controller(&mut self, deadline: Instant) -> Result<(), LinkError> {
        loop {
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            self.cleanup_if_dead();
            if self.controller_attached() {
                let _ = self.endpoint.drain();
                return Ok(());
            }
            if let Some(status) = self.process_status() {
                return Err(LinkError::Disconnected(format!(
                    "the controller node process exited ({status}) before attaching to {:?}",
                    self.opts.service
                )));
            }
            if Instant::now() >= deadline {
                return Err(LinkError::Disconnected(format!(
                    "no controller attached to HIL service {:?} within the wait",
                    self.opts.service
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    pub(super) fn send_hello(&mut self, wanted: &WireSpec, flags: u32, why: u32) {
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: self.next_seq.unwrap_or(0),
                flags: flags | self.wake_flag(),
                reason: why,
                pid: std::process::id(),
                ..FrameHeader::default()
            },
            spec: *wanted,
            ..SampleFrame::default()
        };
        frame.seal();
        let _ = self.endpoint.send(frame);
    }

    /// Reads a hello answer: `Some(verdict)` for an answer to a hello (of this session or, a
    /// controller's mistake, of another: refused, as one naming no process, pid 0).
    pub(super) fn hello_answer(
        &mut self,
        frame: &CommandFrame,
        wanted: &WireSpec,
    ) -> Option<HelloVerdict> {
        let h = frame.header;
        if !frame.verify() || (h.flags & FLAG_HELLO == 0 && h.session != self.session) {
            self.stats.foreign_frames += 1;
            return None;
        }
        if h.flags & FLAG_HELLO == 0 {
            self.stats.late_commands += 1;
            return None;
        }
        let verdict = if h.session != self.session {
            HelloVerdict::Refused(format!(
                "the controller (pid {}, {}) answered the hello with session {}, this run is \
                 session {}",
                h.pid,
                frame.spec.describe(),
                handshake::format_session(h.session),
                handshake::format_session(self.session)
            ))
        } else if h.pid == 0 {
            HelloVerdict::Refused(format!(
                "the controller ({}) answered the hello with pid 0: a controller names its \
                 process in every frame",
                frame.spec.describe()
            ))
        } else {
            judge_answer(self.session, wanted, h.flags, h.reason, &frame.spec, h.pid)
        };
        if verdict == HelloVerdict::Accepted {
            self.answered_by = Some(AnsweredBy {
                pid: h.pid,
                spec: frame.spec,
                node: self.services.node_name_of(&self.node, h.pid),
            });
        }
        if let HelloVerdict::Refused(msg) = &verdict {
            if h.flags & FLAG_REJECT == 0 {
                // The controller accepted, this side does not: tell it.
                let wrong_session = h.session != self.session
                    || (frame.spec.bound_session != 0 && frame.spec.bound_session != self.session);
                let why = if wrong_session {
                    reason::WRONG_SESSION
                } else {
                    reason::SPEC_MISMATCH
                };
                self.send_hello(wanted, REFUSAL_FLAGS, why);
            }
            self.stats.hellos_refused += 1;
            if self.last_refusal.as_deref() != Some(msg) {
                eprintln!("hil: {msg}; waiting for this run's controller");
                self.last_refusal = Some(msg.clone());
            }
        }
        Some(verdict)
    }

    /// Says hello until a controller of this session and spec answers (or `deadline`).
    pub(super) fn handshake(
        &mut self,
        wanted: WireSpec,
        deadline: Instant,
    ) -> Result<(), LinkError> {
        let refused = |link: &Self, what: String| {
            LinkError::Refused(match &link.last_refusal {
                Some(r) => format!("{what}; last refusal: {r}"),
                None => what,
            })
        };
        loop {
            if let Err(e) = self.wait_for_controller(deadline) {
                return Err(match e {
                    LinkError::Interrupted(s) => LinkError::Interrupted(s),
                    e => refused(self, e.to_string()),
                });
            }
            self.send_hello(&wanted, FLAG_HELLO, 0);
            let until = (Instant::now() + HELLO_WAIT).min(deadline);
            loop {
                let frame = self
                    .endpoint
                    .receive_until(until)
                    .map_err(LinkError::Disconnected)?;
                let Some(frame) = frame else { break };
                match self.hello_answer(&frame, &wanted) {
                    Some(HelloVerdict::Accepted) => {
                        self.resync = true;
                        self.last_refusal = None;
                        return Ok(());
                    }
                    Some(HelloVerdict::Refused(_)) => break,
                    None => {}
                }
            }
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            if let Some(status) = self.process_status() {
                return Err(refused(
                    self,
                    format!("the controller node this run started exited ({status})"),
                ));
            }
            if Instant::now() >= deadline {
                return Err(refused(
                    self,
                    format!(
                        "no controller of this run ({}, session {}) answered on HIL service {:?} \
                         within {:?}",
                        wanted.describe(),
                        handshake::format_session(self.session),
                        self.opts.service,
                        self.opts.connect_timeout
                    ),
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
