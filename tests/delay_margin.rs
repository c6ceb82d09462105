//! Why a free-running link must answer inside the period: the decentralized and coordinated
//! loops (the paper's design, which neglects the computing delay) are bounded when the command
//! for sample k is applied over [t_k, t_k + d], and diverge when it comes one period late. A
//! real-time PIL run whose commands arrive a period late (QEMU's serial path alone takes about
//! 1 ms a round trip) therefore cannot stay bounded; see the README.

use fip_host_sim::params::Params;
use fip_host_sim::plant::PlantKind;
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_host_sim::sim::link::{ControllerLink, InProcess, LinkError};
use fip_host_sim::sim::metrics::Divergence;
use fip_shared::{ActuatorCommand, ControllerMode, SensorSample};
use std::collections::VecDeque;

/// The controller's commands applied `periods` periods late (zero before the first arrives).
struct Late {
    inner: InProcess,
    periods: usize,
    queue: VecDeque<ActuatorCommand>,
}

impl ControllerLink for Late {
    fn exchange(&mut self, s: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.queue.push_back(self.inner.exchange(s)?);
        let mut out = if self.queue.len() > self.periods {
            self.queue.pop_front().unwrap_or_default()
        } else {
            ActuatorCommand::default()
        };
        out.seq = s.seq;
        out.t_us = s.t_us;
        Ok(out)
    }
}

fn run(mode: ControllerMode, periods: usize) -> closed_loop::RunResult {
    let scn = Scenario {
        mode,
        plant: PlantKind::Flexible,
        params: Params::nominal(),
        theta0_rad: 10f64.to_radians(),
        duration_s: 10.0,
        stop_on_divergence: true,
        events: Default::default(),
    };
    let mut link = Late {
        inner: scn.in_process_link(),
        periods,
        queue: VecDeque::new(),
    };
    closed_loop::run(&scn, &mut link).unwrap()
}

#[test]
fn one_period_of_command_delay_destabilises_the_flexible_loop() {
    for mode in [ControllerMode::Decentralized, ControllerMode::Coordinated] {
        let on_time = run(mode, 0);
        assert!(
            !on_time.report.diverged,
            "{mode:?} on time: {:?}",
            on_time.report
        );
        let late = run(mode, 1);
        println!(
            "{mode:?}: one period late diverges ({:?} at {:?} s)",
            late.report.divergence, late.report.diverged_at_s
        );
        assert_eq!(
            late.report.divergence,
            Some(Divergence::LimitCycle),
            "{mode:?}"
        );
    }
}
