//! The paper's cases (Figs. 3 and 4) and the robustness sweep, as data, run one after another.

use super::closed_loop::{self, RunResult, Scenario};
use super::link::ControllerLink;
use crate::params::Params;
use crate::plant::PlantKind;
use fip_shared::ControllerMode;

/// One named run of the study.
#[derive(Clone, Debug)]
pub struct Case {
    /// Name in summary.json and the table.
    pub name: String,
    /// The run.
    pub scenario: Scenario,
    /// Whether the linearised loop's largest real part is reported (linear controllers only).
    pub linear: bool,
}

fn case(
    name: &str,
    mode: ControllerMode,
    plant: PlantKind,
    params: &Params,
    theta0_deg: f64,
    duration_s: f64,
) -> Case {
    Case {
        name: name.to_string(),
        scenario: Scenario {
            mode,
            plant,
            params: params.clone(),
            theta0_rad: theta0_deg.to_radians(),
            duration_s,
            stop_on_divergence: true,
            events: Default::default(),
        },
        linear: matches!(mode, ControllerMode::Lqg | ControllerMode::Decentralized),
    }
}

/// The paper's cases with limits that do not bind (the paper names none), from `theta0_deg`.
pub fn paper_cases(params: &Params, theta0_deg: f64, duration_s: f64) -> Vec<Case> {
    use ControllerMode::*;
    use PlantKind::*;
    vec![
        case(
            "lqg-rigid-plant",
            Lqg,
            Rigid,
            params,
            theta0_deg,
            duration_s,
        ),
        case("lqg-only", Lqg, Flexible, params, theta0_deg, duration_s),
        case(
            "decentralized",
            Decentralized,
            Flexible,
            params,
            theta0_deg,
            duration_s,
        ),
        case(
            "coordinated",
            Coordinated,
            Flexible,
            params,
            theta0_deg,
            duration_s,
        ),
        case(
            "integral", Integral, Flexible, params, theta0_deg, duration_s,
        ),
    ]
}

/// The same comparison with the IP02's real 10 V amplifier limit on u1.
pub fn limited_cases(params: &Params, theta0_deg: f64, duration_s: f64) -> Vec<Case> {
    let mut p = params.clone();
    p.limits.u1_max_v = 10.0;
    [
        ControllerMode::Decentralized,
        ControllerMode::Coordinated,
        ControllerMode::Integral,
    ]
    .into_iter()
    .map(|m| {
        let mut c = case(
            &format!("{}-10v", m.name()),
            m,
            PlantKind::Flexible,
            &p,
            theta0_deg,
            duration_s,
        );
        c.linear = false;
        c
    })
    .collect()
}

/// A plant or start away from the nominal case.
#[derive(Clone, Debug)]
pub struct Variant {
    /// Short name, e.g. `theta0=5deg` or `ei=0.7x`.
    pub name: String,
    /// Parameters.
    pub params: Params,
    /// Initial tilt (deg).
    pub theta0_deg: f64,
}

/// Initial tilts from 5 to 15 degrees, and beam stiffness and tip mass off by 30 %.
pub fn sweep_variants(params: &Params) -> Vec<Variant> {
    let mut v: Vec<Variant> = [5.0, 7.5, 12.5, 15.0]
        .into_iter()
        .map(|d| Variant {
            name: format!("theta0={d}deg"),
            params: params.clone(),
            theta0_deg: d,
        })
        .collect();
    for f in [0.7, 1.3] {
        let mut p = params.clone();
        p.beam.ei_nm2 *= f;
        v.push(Variant {
            name: format!("ei={f}x"),
            params: p,
            theta0_deg: 10.0,
        });
        let mut p = params.clone();
        p.tip.mass_kg *= f;
        v.push(Variant {
            name: format!("tip_mass={f}x"),
            params: p,
            theta0_deg: 10.0,
        });
    }
    v
}

/// Runs a case behind a fresh link made by `make_link`.
pub fn run_case(
    case: &Case,
    make_link: &mut dyn FnMut(&Scenario) -> anyhow::Result<Box<dyn ControllerLink>>,
) -> anyhow::Result<RunResult> {
    let mut link = make_link(&case.scenario)?;
    closed_loop::run(&case.scenario, link.as_mut())
}

/// Relative cut of `new` against `base`, in percent (positive = smaller).
pub fn cut_pct(base: f64, new: f64) -> f64 {
    100.0 * (base - new) / base
}
