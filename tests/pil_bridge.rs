//! The PIL bridge in the controller node's seat: the HIL plant side (`HilLink`, unchanged)
//! drives the firmware under QEMU through the iceoryx2 services, and the commands match the
//! in-process run to the bit.

use fip_host_sim::cli::common::{PlantArg, ScenarioArgs};
use fip_host_sim::hil::{HilLink, LinkOptions, Wake};
use fip_host_sim::pil::bridge::{self, BridgeOptions};
use fip_host_sim::pil::{settings_of, PilSession};
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_host_sim::sim::link::ControllerLink;
use fip_shared::ControllerMode;
use fip_tests::pil::{bits, firmware_elf, scratch, Recording};
use std::time::Duration;

#[test]
fn the_hil_plant_side_drives_the_firmware_through_the_bridge() {
    let mode = ControllerMode::Coordinated;
    let args = ScenarioArgs {
        plant: PlantArg::Flexible,
        params: None,
        theta0_deg: 10.0,
        duration: 2.0,
        seed: None,
        out: scratch("bridge-unused"),
        ..Default::default()
    };
    let scn = Scenario::from_args(mode, &args).unwrap();
    let service = format!("fip/pil-bridge-test-{}", std::process::id());
    let prefix = format!("fippilb{}_", std::process::id());

    let opts = BridgeOptions {
        service: service.clone(),
        iox_prefix: prefix.clone(),
        mode,
        settings: settings_of(&scn.controller_config()),
        idle_exit: Duration::from_secs(60),
    };
    let elf = firmware_elf();
    let files = scratch("bridge");
    let steps = scn.periods() as usize + 1;
    let bridge = std::thread::spawn(move || {
        let mut pil = PilSession::start(&elf, &files, opts.mode, opts.settings, steps)?;
        let stats = bridge::serve(&opts, &mut pil.link)?;
        Ok::<_, anyhow::Error>((stats, pil.finish()?))
    });

    let mut lo = LinkOptions::lockstep(&service, &prefix, Wake::Event);
    lo.pin = false;
    lo.command_timeout = Duration::from_secs(10);
    lo.connect_timeout = Duration::from_secs(30);
    lo.expected_samples = steps;
    let mut hil = HilLink::connect(lo, None).unwrap();
    hil.configure(&scn.controller_spec()).unwrap();
    let mut target = Recording {
        inner: &mut hil,
        commands: Vec::new(),
    };
    let run = closed_loop::run(&scn, &mut target).unwrap();
    let target_commands = target.commands;
    hil.end_session();
    let (stats, report) = bridge.join().unwrap().unwrap();
    drop(hil);

    let mut host_link = scn.in_process_link();
    let mut host = Recording {
        inner: &mut host_link,
        commands: Vec::new(),
    };
    closed_loop::run(&scn, &mut host).unwrap();

    assert!(run.link_error.is_none(), "{:?}", run.link_error);
    assert_eq!(target_commands.len(), steps);
    assert_eq!(host.commands.len(), steps);
    for (h, t) in host.commands.iter().zip(&target_commands) {
        assert_eq!(bits(h), bits(t), "seq {}: host {h:?} target {t:?}", h.seq);
    }
    assert_eq!(
        (stats.forwarded, stats.refused, stats.sessions),
        (steps as u64, 0, 1)
    );
    assert_eq!(report.firmware.steps as usize, steps);
    println!("bridge: {stats:?}; target {:?}", report.firmware);
}
