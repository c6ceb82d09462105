//! One period's exchange: the sample frame, sending it, judging what comes back (answer,
//! foreign, late, refusal), lockstep's wait and realtime's deadline with the held command.

use super::*;

/// What a received command frame means for the sample in flight.
enum Verdict {
    Answer(ActuatorCommand),
    Foreign,
    Late,
    Fail(LinkError),
}

impl HilLink {
    fn frame_for(&self, sample: &SensorSample) -> SampleFrame {
        let mut flags = self.wake_flag();
        if self.resync {
            flags |= FLAG_RESYNC;
        }
        if self.opts.realtime {
            flags |= FLAG_REALTIME;
        }
        let mut frame = SampleFrame {
            header: FrameHeader {
                session: self.session,
                seq: sample.seq,
                flags,
                ..FrameHeader::default()
            },
            spec: WireSpec::default(),
            sample: *sample,
        };
        frame.seal();
        frame
    }

    fn judge(&mut self, frame: &CommandFrame, seq: u32) -> Verdict {
        if !frame.verify() {
            return Verdict::Fail(LinkError::Protocol(format!(
                "command frame for sample {seq} is corrupt (magic {:#x}, checksum mismatch)",
                frame.header.magic
            )));
        }
        if frame.header.session != self.session {
            return Verdict::Foreign;
        }
        let h = &frame.header;
        if h.flags & FLAG_HELLO != 0 {
            return Verdict::Late; // a repeated hello answer
        }
        if h.flags & FLAG_REJECT != 0 {
            return Verdict::Fail(LinkError::Protocol(format!(
                "the controller refused sample {}: {}",
                h.seq,
                reason::describe(h.reason)
            )));
        }
        if h.seq != frame.command.seq {
            return Verdict::Fail(LinkError::Protocol(format!(
                "command frame numbered {} carries command {}",
                h.seq, frame.command.seq
            )));
        }
        if h.seq == seq {
            let by = self.answered_by.as_ref().map_or(0, |a| a.pid);
            if h.pid != by {
                return Verdict::Fail(LinkError::Protocol(format!(
                    "the command for sample {seq} comes from pid {}, the controller that answered \
                     the hello is pid {by}",
                    h.pid
                )));
            }
            if frame.command.t_us != self.in_flight_t_us {
                return Verdict::Fail(LinkError::Protocol(format!(
                    "the command for sample {seq} carries t_us {}, the sample's is {}",
                    frame.command.t_us, self.in_flight_t_us
                )));
            }
            return Verdict::Answer(frame.command);
        }
        if h.seq.wrapping_sub(seq) as i32 > 0 {
            return Verdict::Fail(LinkError::Protocol(format!(
                "out-of-order command: waiting for {seq}, got {}",
                h.seq
            )));
        }
        if self.opts.realtime {
            Verdict::Late
        } else {
            Verdict::Fail(LinkError::Protocol(format!(
                "duplicated or replayed command: waiting for {seq}, got {} again",
                h.seq
            )))
        }
    }

    pub(super) fn send(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        let frame = self.frame_for(sample);
        self.in_flight_t_us = sample.t_us;
        let t = Instant::now();
        match self.endpoint.send(frame) {
            Ok(()) => Ok(t),
            Err(SendFailure::NoReceiver) => Err(LinkError::Disconnected(format!(
                "no controller subscribes to {:?}",
                self.opts.service
            ))),
            Err(SendFailure::Middleware(e)) => Err(LinkError::Disconnected(e)),
        }
    }

    fn check_seq(&mut self, seq: u32) -> Result<u32, LinkError> {
        match self.next_seq {
            Some(expected) if expected != seq => {
                return Err(LinkError::Protocol(format!(
                    "the plant skipped or repeated a sample: sent {seq}, the next is {expected}"
                )))
            }
            None => self.first_seq = seq,
            _ => {}
        }
        Ok(seq.wrapping_sub(self.first_seq))
    }

    fn answered(&mut self, seq: u32, cmd: ActuatorCommand, rt_ns: f64) -> ActuatorCommand {
        self.stats.round_trip.push(rt_ns);
        self.stats.answered_round_trip.push(rt_ns);
        self.stats.exchanged += 1;
        self.stats.answered += 1;
        self.stats.answered_since_reconnect += 1;
        self.next_seq = Some(seq.wrapping_add(1));
        self.resync = false;
        self.consecutive_misses = 0;
        self.last_command = cmd;
        cmd
    }

    /// Receives until `until` for the command answering `seq` (sent at `t_send`): frames of
    /// another session and late answers are counted and skipped; `Ok(None)` when none came.
    fn answer_until(
        &mut self,
        seq: u32,
        t_send: Instant,
        until: Instant,
    ) -> Result<Option<ActuatorCommand>, LinkError> {
        while let Some(frame) = self
            .endpoint
            .receive_until(until)
            .map_err(LinkError::Disconnected)?
        {
            match self.judge(&frame, seq) {
                Verdict::Answer(cmd) => {
                    let rt = t_send.elapsed().as_nanos() as f64;
                    return Ok(Some(self.answered(seq, cmd, rt)));
                }
                Verdict::Foreign => self.stats.foreign_frames += 1,
                Verdict::Late => self.stats.late_commands += 1,
                Verdict::Fail(e) => return Err(e),
            }
        }
        Ok(None)
    }

    pub(super) fn exchange_lockstep(
        &mut self,
        sample: &SensorSample,
    ) -> Result<ActuatorCommand, LinkError> {
        let seq = sample.seq;
        self.check_seq(seq)?;
        let mut t_send = self.send_or_recover(sample)?;
        let mut give_up = t_send + self.opts.command_timeout;
        loop {
            let slice_end = give_up.min(Instant::now() + LIVENESS_SLICE);
            if let Some(cmd) = self.answer_until(seq, t_send, slice_end)? {
                return Ok(cmd);
            }
            if let Some(sig) = interrupt::requested() {
                return Err(LinkError::Interrupted(sig));
            }
            if let Peer::Dead { pid } = self.controller_peer() {
                self.handle_death_lockstep(pid, seq, t_send.elapsed())?;
                t_send = self.send_or_recover(sample)?;
                give_up = t_send + self.opts.command_timeout;
                continue;
            }
            if Instant::now() >= give_up {
                return Err(LinkError::Timeout { seq });
            }
        }
    }

    fn send_or_recover(&mut self, sample: &SensorSample) -> Result<Instant, LinkError> {
        match self.send(sample) {
            Ok(t) => Ok(t),
            Err(e) => match self.controller_peer() {
                Peer::Dead { pid } => {
                    self.handle_death_lockstep(pid, sample.seq, Duration::ZERO)?;
                    self.send(sample)
                }
                _ => Err(e),
            },
        }
    }

    pub(super) fn exchange_realtime(
        &mut self,
        sample: &SensorSample,
    ) -> Result<ActuatorCommand, LinkError> {
        let seq = sample.seq;
        let idx = self.check_seq(seq)?;
        if self.rt_machine.is_none() && self.rt_machine_report.is_none() {
            // From the first release to the end of the run: the CPUs kept busy, the machine's
            // wake-up lateness probed against the plant's slack, the machine measured.
            self.rt_machine = Some(crate::realtime::RunMachine::start(
                self.opts.keep_cpus,
                Some(self.pacer.clock()),
                &self.keep_cpus_on,
                self.opts.rt_priority,
                self.opts.plant_slack,
            ));
        }
        let (due, late_ns) = self.pacer.wait_release(idx);
        let now = Instant::now();
        self.releases = Some(self.releases.map_or((now, now), |(first, _)| (first, now)));
        self.stats.jitter.push(late_ns);
        let overrun = late_ns > self.opts.plant_slack.as_nanos() as f64;
        if overrun {
            self.stats.plant_overruns += 1;
        }
        if let Some(sig) = interrupt::requested() {
            return Err(LinkError::Interrupted(sig));
        }
        if self.absent.is_some() {
            return self.absent_period(sample);
        }
        let t_send = match self.send(sample) {
            Ok(t) => t,
            Err(e) => {
                let what = match self.controller_peer() {
                    Peer::Dead { pid } => self.describe_death(pid, seq, Duration::ZERO),
                    _ => e.to_string(),
                };
                return self.lost_realtime(sample, what);
            }
        };
        // After a miss: is the controller still alive? Read from the node registry (tens of
        // us, more in a debug build) while the controller computes this period's answer.
        if std::mem::take(&mut self.liveness_due) {
            if let Peer::Dead { pid } = self.controller_peer() {
                let what = self.describe_death(pid, seq, t_send.elapsed());
                return self.lost_realtime(sample, what);
            }
        }
        // Due within the deadline, and before the next release; a late release (catching up
        // after a stall) still waits a little for its command, which usually comes in 50 us.
        let period = Duration::from_micros(SAMPLE_PERIOD_US);
        let wait_end = (t_send + COMMAND_DEADLINE)
            .min((due + period - INTEGRATION_MARGIN).max(t_send + CATCH_UP_WAIT));
        if let Some(cmd) = self.answer_until(seq, t_send, wait_end)? {
            return Ok(cmd);
        }
        self.liveness_due = true;
        // No command by the deadline: hold the last one (renumbered to answer `sample`).
        self.stats
            .round_trip
            .push(wait_end.duration_since(t_send).as_nanos() as f64);
        if overrun {
            // The plant was late: not the controller's miss, and not evidence that it is silent.
            self.stats.misses_on_overrun += 1;
        } else {
            self.stats.controller_misses += 1;
            self.consecutive_misses += 1;
            if self.consecutive_misses > self.opts.max_consecutive_misses {
                return Err(LinkError::Timeout { seq });
            }
        }
        self.stats.exchanged += 1;
        self.next_seq = Some(seq.wrapping_add(1));
        let mut held = self.last_command;
        held.seq = seq;
        held.t_us = sample.t_us;
        Ok(held)
    }
}
