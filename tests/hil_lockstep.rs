//! HIL over iceoryx2 in lockstep is bit-identical to the in-process loop, sample for sample,
//! with the controller node in a separate `host-sim controller` process.

use fip_host_sim::hil::run::synthetic_sample;
use fip_host_sim::hil::spawn::NodeCommand;
use fip_host_sim::hil::{HilLink, LinkOptions, Wake};
use fip_host_sim::sim::link::{ControllerLink, ControllerSpec, InProcess};
use fip_shared::ControllerMode;
use fip_tests::{command_bits, host_sim_bin, iox_leftovers, out_dir, summary, unique_rig};
use std::process::Command;

fn node(service: &str, prefix: &str, mode: ControllerMode) -> NodeCommand {
    NodeCommand {
        exe: host_sim_bin(),
        service: service.into(),
        iox_prefix: prefix.into(),
        mode,
        cpu: None,
        rt_priority: None,
        echo: false,
        u1_max_v: None,
        u2_max_n: None,
        session: None,
        design: None,
        extra: Vec::new(),
    }
}

fn compare(mode: ControllerMode, wake: Wake, tag: &str) {
    const N: u32 = 5_000;
    let (service, prefix) = unique_rig(tag);
    {
        let mut opts = LinkOptions::lockstep(&service, &prefix, wake);
        opts.expected_samples = N as usize;
        let process = node(&service, &prefix, mode).spawn().unwrap();
        let mut hil = HilLink::connect(opts, Some(process)).unwrap();
        hil.configure(&ControllerSpec::nominal(mode)).unwrap();
        let mut local = InProcess::new(mode);
        for k in 0..N {
            let s = synthetic_sample(k);
            let a = hil
                .exchange(&s)
                .unwrap_or_else(|e| panic!("sample {k}: {e}"));
            let b = local.exchange(&s).unwrap();
            assert_eq!(a.seq, k, "command {} answers sample {k}", a.seq);
            assert_eq!(command_bits(&a), command_bits(&b), "sample {k} differs");
        }
        let st = hil.stats();
        assert_eq!(st.exchanged, u64::from(N));
        assert_eq!(st.round_trip.len(), N as usize);
        assert_eq!(st.foreign_frames + st.late_commands + st.reconnects, 0);
    }
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
}

#[test]
fn lockstep_busy_poll_is_bit_identical_coordinated() {
    compare(ControllerMode::Coordinated, Wake::BusyPoll, "bitbusy");
}

#[test]
fn lockstep_event_is_bit_identical_lqg() {
    compare(ControllerMode::Lqg, Wake::Event, "bitevent");
}

#[test]
fn cli_lockstep_link_only_starts_its_node_and_cleans_up() {
    let (service, prefix) = unique_rig("clilock");
    let out = out_dir("clilock");
    let o = Command::new(host_sim_bin())
        .args([
            "hil",
            "--controller",
            "decentralized",
            "--mode",
            "lockstep",
            "--link-only",
        ])
        .args([
            "--duration",
            "2",
            "--service",
            &service,
            "--iox-prefix",
            &prefix,
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "hil failed: {err}");
    let s = summary(&out);
    assert_eq!(s["link_samples"], 1000);
    assert_eq!(s["last_command_seq"], 999);
    assert_eq!(s["hil_mode"], "lockstep");
    assert!(s["round_trip_us"]["p50"].as_f64().unwrap() > 0.0);
    assert!(
        iox_leftovers(&prefix).is_empty(),
        "{:?}",
        iox_leftovers(&prefix)
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The paper's coordinated run from 10 degrees on the flexible plant, over HIL in lockstep and
/// in-process: every row of the run (plant state, sensors, applied inputs, the controller's
/// reference model and adaptive signals) is the same to the bit.
#[test]
fn lockstep_paper_coordinated_run_is_bit_identical_to_in_process() {
    use fip_host_sim::params::Params;
    use fip_host_sim::plant::PlantKind;
    use fip_host_sim::sim::closed_loop::{run, Scenario};
    let scn = Scenario {
        mode: ControllerMode::Coordinated,
        plant: PlantKind::Flexible,
        params: Params::nominal(),
        theta0_rad: 10f64.to_radians(),
        duration_s: 10.0,
        stop_on_divergence: true,
        events: Default::default(),
    };
    let (service, prefix) = unique_rig("paperrun");
    let over_hil = {
        let mut opts = LinkOptions::lockstep(&service, &prefix, Wake::BusyPoll);
        opts.expected_samples = scn.periods() as usize + 1;
        let spec = scn.controller_spec();
        let mut cmd = node(&service, &prefix, scn.mode);
        cmd.u1_max_v = Some(spec.config.u1_max_v);
        cmd.u2_max_n = Some(spec.config.u2_max_n);
        let mut hil = HilLink::connect(opts, Some(cmd.spawn().unwrap())).unwrap();
        hil.configure(&spec).unwrap();
        run(&scn, &mut hil).unwrap()
    };
    let in_process = run(&scn, &mut scn.in_process_link()).unwrap();
    assert!(over_hil.link_error.is_none(), "{:?}", over_hil.link_error);
    assert_eq!(over_hil.rows.len(), scn.periods() as usize + 1);
    assert_eq!(over_hil.rows.len(), in_process.rows.len());
    for (k, (a, b)) in over_hil.rows.iter().zip(&in_process.rows).enumerate() {
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "row {k} differs");
    }
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
}
