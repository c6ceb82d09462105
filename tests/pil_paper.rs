//! The paper's coordinated run (flexible plant, 10 degrees, 10 s) with the controller on the
//! emulated Cortex-M4F matches the in-process run to the bit: every command and run.csv.

use fip_host_sim::cli::common::{PlantArg, ScenarioArgs};
use fip_host_sim::pil::{settings_of, PilSession};
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_shared::ControllerMode;
use fip_tests::pil::{bits, firmware_elf, scratch, Recording};

/// Runs `scn` in-process and on the target; asserts every command and run.csv are identical.
fn assert_pil_matches_in_process(scn: &Scenario, name: &str) {
    let mut host_link = scn.in_process_link();
    let mut host = Recording {
        inner: &mut host_link,
        commands: Vec::new(),
    };
    let host_run = closed_loop::run(scn, &mut host).unwrap();

    let mut pil = PilSession::start(
        &firmware_elf(),
        &scratch(&format!("{name}-pil")),
        scn.mode,
        settings_of(&scn.controller_config()),
        scn.periods() as usize + 1,
    )
    .unwrap();
    let mut target = Recording {
        inner: &mut pil.link,
        commands: Vec::new(),
    };
    let target_run = closed_loop::run(scn, &mut target).unwrap();
    let target_commands = target.commands;
    let report = pil.finish().unwrap();

    assert!(host_run.link_error.is_none() && target_run.link_error.is_none());
    assert!(
        host.commands.len() > 100,
        "{name}: {} periods",
        host.commands.len()
    );
    assert_eq!(host.commands.len(), target_commands.len());
    for (h, t) in host.commands.iter().zip(&target_commands) {
        assert_eq!(
            bits(h),
            bits(t),
            "{name} seq {}: host {h:?} target {t:?}",
            h.seq
        );
    }
    let extra = serde_json::Map::new();
    let (dir_host, dir_target) = (
        scratch(&format!("{name}-host")),
        scratch(&format!("{name}-tgt")),
    );
    host_run.write(&dir_host, scn, &extra).unwrap();
    target_run.write(&dir_target, scn, &extra).unwrap();
    let csv_host = std::fs::read(dir_host.join("run.csv")).unwrap();
    let csv_target = std::fs::read(dir_target.join("run.csv")).unwrap();
    assert!(csv_host == csv_target, "{name}: run.csv differs");

    let (mean, max) = report.instructions_mean_max();
    println!(
        "{name} on the target: {} steps, {mean:.1} mean / {max} max instructions per step, \
         stack peak {} B; {}",
        report.instructions.len(),
        report.firmware.stack_peak_bytes,
        host_run.one_line()
    );
    // Within the budget of the paper's coordinated run (tests/budgets/target.toml, +3 %).
    let b = fip_tests::budgets::Budgets::load();
    let limit_mean = b.limit("mps2-an386", "instructions_coordinated_mean");
    let limit_max = b.limit("mps2-an386", "instructions_coordinated_max");
    assert!(
        mean <= limit_mean && f64::from(max) <= limit_max,
        "{name}: {mean:.1} mean / {max} max instructions per step, budget +3 %: \
         {limit_mean:.1} / {limit_max:.0}"
    );
}

fn paper_scenario(mode: ControllerMode) -> Scenario {
    let args = ScenarioArgs {
        plant: PlantArg::Flexible,
        params: None,
        theta0_deg: 10.0,
        duration: 10.0,
        seed: None,
        out: scratch("paper-unused"),
        ..Default::default()
    };
    Scenario::from_args(mode, &args).unwrap()
}

#[test]
fn the_coordinated_paper_run_on_the_target_matches_in_process_to_the_bit() {
    assert_pil_matches_in_process(&paper_scenario(ControllerMode::Coordinated), "coordinated");
}

/// With the amplifier's 10 V limit the saturation binds: the limit must reach the target's
/// controller through the configuration frame for the runs to agree.
#[test]
fn the_10v_limited_coordinated_run_matches_too() {
    let mut scn = paper_scenario(ControllerMode::Coordinated);
    scn.params.limits.u1_max_v = 10.0;
    assert_eq!(scn.controller_config().u1_max_v, 10.0);
    assert_pil_matches_in_process(&scn, "coordinated-10v");
}
