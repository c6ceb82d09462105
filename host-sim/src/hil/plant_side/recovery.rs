//! A controller that died or went silent: restarting one this link started, describing the
//! death, and in realtime the absent periods (safe output held) until a controller is back.

use super::*;

impl HilLink {
    /// Starts the controller again if this link started it (and may restart it).
    fn respawn_if_ours(&mut self) -> Result<(), LinkError> {
        let Some(cmd) = self.respawn.clone() else {
            return Ok(());
        };
        if self.process_status().is_none() && self.process.is_some() {
            return Ok(()); // still running (dead in iceoryx2's eyes only for a moment)
        }
        if self.stats.respawns >= u64::from(MAX_RESPAWNS) {
            return Err(LinkError::Disconnected(format!(
                "the controller died again after {MAX_RESPAWNS} restarts"
            )));
        }
        if let Some(mut old) = self.process.take() {
            old.finish(Duration::ZERO);
        }
        let p = cmd
            .spawn()
            .map_err(|e| LinkError::Disconnected(format!("cannot restart the controller: {e}")))?;
        eprintln!(
            "hil: restarted the controller node (pid {})",
            p.pid().unwrap_or(0)
        );
        self.process = Some(p);
        self.stats.respawns += 1;
        Ok(())
    }

    pub(super) fn describe_death(&mut self, pid: i32, seq: u32, waited: Duration) -> String {
        let cleaned = self.services.cleanup_dead(&self.node);
        self.stats.dead_nodes_cleaned += cleaned;
        let status = self
            .process_status()
            .map(|s| format!(", {s}"))
            .unwrap_or_default();
        format!(
            "controller node (pid {pid}{status}) died while sample {seq} was in flight \
             (noticed {:.2} ms after sending it); {cleaned} dead node(s) cleaned up",
            waited.as_secs_f64() * 1e3
        )
    }

    /// Lockstep: the controller died while sample `seq` was in flight: clean up after it, then
    /// fail, or (re)start and wait for a controller, say hello and resend.
    pub(super) fn handle_death_lockstep(
        &mut self,
        pid: i32,
        seq: u32,
        waited: Duration,
    ) -> Result<(), LinkError> {
        let what = self.describe_death(pid, seq, waited);
        let Some(wait) = self.opts.restart_wait else {
            return Err(LinkError::Disconnected(what));
        };
        eprintln!("hil: {what}; waiting up to {wait:?} for a controller to attach");
        self.respawn_if_ours()?;
        let wanted = self.configured.expect("configured before exchanging");
        self.handshake(wanted, Instant::now() + wait)
            .map_err(|e| LinkError::Disconnected(format!("{what}; then {e}")))?;
        self.stats.reconnects += 1;
        self.stats.answered_since_reconnect = 0;
        self.resync = true;
        eprintln!("hil: a controller attached again; resynchronising at sample {seq}");
        Ok(())
    }

    /// Realtime: the controller is gone (`what`); fail, or with a restart window go on with
    /// the safe output while it comes back.
    pub(super) fn lost_realtime(
        &mut self,
        sample: &SensorSample,
        what: String,
    ) -> Result<ActuatorCommand, LinkError> {
        let Some(wait) = self.opts.restart_wait else {
            return Err(LinkError::Disconnected(what));
        };
        eprintln!(
            "hil: {what}; the plant runs on with the safe output held, for up to {wait:?} \
             until a controller is back"
        );
        self.respawn_if_ours()?;
        self.absent = Some(Absent {
            since: Instant::now(),
            hello_sent: None,
        });
        self.absent_period(sample)
    }

    /// Realtime, controller away: the safe output for this period; says hello to a controller
    /// that attached and takes it back when it answers.
    pub(super) fn absent_period(
        &mut self,
        sample: &SensorSample,
    ) -> Result<ActuatorCommand, LinkError> {
        let Some(mut a) = self.absent else {
            unreachable!("only called while the controller is away")
        };
        let wait = self.opts.restart_wait.unwrap_or_default();
        self.stats.absent_periods += 1;
        self.stats.exchanged += 1;
        self.stats
            .round_trip
            .push(COMMAND_DEADLINE.as_nanos() as f64);
        self.next_seq = Some(sample.seq.wrapping_add(1));
        if a.since.elapsed() > wait {
            return Err(LinkError::Disconnected(format!(
                "no controller came back within {wait:?}{}",
                self.last_refusal
                    .as_ref()
                    .map(|r| format!(" (last refusal: {r})"))
                    .unwrap_or_default()
            )));
        }
        self.cleanup_if_dead();
        if self.process_status().is_some() {
            self.respawn_if_ours()?;
        }
        let wanted = self.configured.expect("configured before exchanging");
        if a.hello_sent.is_none_or(|t| t.elapsed() > HELLO_RETRY) && self.controller_attached() {
            self.send_hello(&wanted, FLAG_HELLO, 0);
            a.hello_sent = Some(Instant::now());
        }
        while let Some(frame) = self
            .endpoint
            .try_receive()
            .map_err(LinkError::Disconnected)?
        {
            match self.hello_answer(&frame, &wanted) {
                Some(HelloVerdict::Accepted) => {
                    self.absent = None;
                    self.resync = true;
                    self.last_refusal = None;
                    self.stats.reconnects += 1;
                    self.stats.answered_since_reconnect = 0;
                    eprintln!(
                        "hil: a controller attached again after {:.0} ms; resynchronising at \
                         sample {}",
                        a.since.elapsed().as_secs_f64() * 1e3,
                        sample.seq.wrapping_add(1)
                    );
                    return Ok(safe_command(sample));
                }
                Some(HelloVerdict::Refused(_)) => a.hello_sent = None,
                None => {}
            }
        }
        self.absent = Some(a);
        Ok(safe_command(sample))
    }
}
