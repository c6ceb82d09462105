//! Why a free-running link must answer inside the period: the decentralized and coordinated
//! loops (the paper's design, which neglects the computing delay) are bounded when the command
//! for sample k is applied over [t_k, t_k + d], and diverge when it comes one period late. A
//! real-time PIL run whose commands arrive a period late (QEMU's serial path alone takes about
//! 1 ms a round trip) therefore cannot stay bounded; see the README. A fractional latency tau
//! (u_{k-1} held over [t_k, t_k + tau)) is tolerated up to a budget, stated as
//! `pil::COMMAND_LATENCY_BUDGET_S` and measured here.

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

/// The paper's case: the flexible plant from a 10 degree tilt, 10 s.
fn paper_case(mode: ControllerMode) -> Scenario {
    Scenario {
        mode,
        plant: PlantKind::Flexible,
        params: Params::nominal(),
        theta0_rad: 10f64.to_radians(),
        duration_s: 10.0,
        stop_on_divergence: true,
        events: Default::default(),
    }
}

fn run(mode: ControllerMode, periods: usize) -> closed_loop::RunResult {
    let scn = paper_case(mode);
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

/// The controller's commands reaching the plant `arrival_s` after their sample (a fractional
/// command latency tau in (0, d)): the plant holds u_{k-1} over [t_k, t_k + tau) and u_k from
/// t_k + tau (switching at an integrator sub-step).
struct Latent {
    inner: InProcess,
    arrival_s: f64,
}

impl ControllerLink for Latent {
    fn exchange(&mut self, s: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.inner.exchange(s)
    }
    fn command_arrival_s(&self) -> f64 {
        self.arrival_s
    }
}

fn run_latent(mode: ControllerMode, arrival_s: f64) -> closed_loop::RunResult {
    let scn = paper_case(mode);
    let mut link = Latent {
        inner: scn.in_process_link(),
        arrival_s,
    };
    closed_loop::run(&scn, &mut link).unwrap()
}

/// The worse of the cart and angle rms-error ratios to the zero-latency run (infinite when the
/// run diverged).
fn error_ratio(r: &closed_loop::RunResult, base: &closed_loop::RunResult) -> f64 {
    if r.report.diverged {
        return f64::INFINITY;
    }
    let x = r.report.rms_x_err_m / base.report.rms_x_err_m;
    let th = r.report.rms_theta_err_rad / base.report.rms_theta_err_rad;
    x.max(th)
}

#[test]
fn a_latency_of_zero_sub_steps_is_the_ideal_zoh_bit_for_bit() {
    let base = run(ControllerMode::Coordinated, 0);
    let zero = run_latent(ControllerMode::Coordinated, 0.0);
    assert_eq!(base.rows, zero.rows);
}

#[test]
fn the_command_latency_budget_of_the_coordinated_loop() {
    use fip_host_sim::pil::COMMAND_LATENCY_BUDGET_S;
    let mode = ControllerMode::Coordinated;
    let substeps = fip_host_sim::plant::Plant::new(&Params::nominal(), PlantKind::Flexible)
        .unwrap()
        .substeps();
    let h = fip_shared::SAMPLE_PERIOD_S / substeps as f64;
    let base = run_latent(mode, 0.0);
    assert!(!base.report.diverged);
    let mut budget = 0.0;
    for j in 1..=substeps {
        let tau = j as f64 * h;
        let r = run_latent(mode, tau);
        let ratio = error_ratio(&r, &base);
        println!(
            "tau {:.3} ms: rms x err {:.5} m, rms theta err {:.5} rad, worse ratio {ratio:.3} \
             ({:?})",
            tau * 1e3,
            r.report.rms_x_err_m,
            r.report.rms_theta_err_rad,
            r.report.divergence
        );
        if ratio <= 1.10 && budget == (j - 1) as f64 * h {
            budget = tau;
        }
    }
    println!(
        "budget: {:.3} ms ({substeps} sub-steps of {:.3} ms)",
        budget * 1e3,
        h * 1e3
    );
    assert!(
        (budget - COMMAND_LATENCY_BUDGET_S).abs() < 1e-9,
        "measured budget {budget} s, stated {COMMAND_LATENCY_BUDGET_S} s"
    );
}

/// Latencies drawn per period from [lo, hi) (a fixed-seed LCG): the jitter of a real-time link.
struct Jittered {
    inner: InProcess,
    arrival_s: f64,
    state: u64,
    lo: f64,
    hi: f64,
}

impl ControllerLink for Jittered {
    fn exchange(&mut self, s: &SensorSample) -> Result<ActuatorCommand, LinkError> {
        self.state = self
            .state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (self.state >> 11) as f64 / (1u64 << 53) as f64;
        self.arrival_s = self.lo + (self.hi - self.lo) * u;
        self.inner.exchange(s)
    }
    fn command_arrival_s(&self) -> f64 {
        self.arrival_s
    }
}

/// Why the real-time rig applies each command at a fixed instant (`host-sim pil --mode
/// realtime --actuation-us`), not at its arrival: a latency well inside the budget but jittering
/// by one sub-step from period to period (0.55-0.8 ms: 3 or 4 sub-steps, what QEMU's byte path
/// measures) moves the cart's rms error by more than 10 % either way, while a fixed latency of
/// 0.6 to 1.2 ms keeps it within 2 %.
#[test]
fn latency_jitter_of_one_sub_step_moves_the_cart_error_more_than_a_fixed_latency() {
    let mode = ControllerMode::Coordinated;
    let base = run_latent(mode, 0.0);
    let scn = paper_case(mode);
    let mut spread: Vec<f64> = Vec::new();
    for seed in 1..=5u64 {
        let mut link = Jittered {
            inner: scn.in_process_link(),
            arrival_s: 0.0,
            state: seed,
            lo: 0.00055,
            hi: 0.0008,
        };
        let r = closed_loop::run(&scn, &mut link).unwrap();
        assert!(!r.report.diverged);
        spread.push(r.report.rms_x_err_m / base.report.rms_x_err_m);
    }
    println!("jittered 0.55-0.8 ms, cart error ratios {spread:.3?}");
    assert!(spread.iter().any(|&x| (x - 1.0).abs() > 0.10), "{spread:?}");
    for tau in [0.0006, 0.0008, 0.0010, 0.0012] {
        let r = run_latent(mode, tau);
        let x = r.report.rms_x_err_m / base.report.rms_x_err_m;
        println!("fixed {:.1} ms: cart error ratio {x:.3}", tau * 1e3);
        assert!((x - 1.0).abs() <= 0.02, "{tau}: {x}");
    }
}
