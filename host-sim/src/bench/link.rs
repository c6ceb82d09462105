//! Benchmark figures of the link: the round trip of one sample and its command between two
//! processes, over iceoryx2 and over a UDP loopback socket (same frames, same checks, same
//! wake-up strategy), and the lockstep real-time factor.

use super::Percentiles;
use crate::hil::run::synthetic_sample;
use crate::hil::spawn::{spawn_exe, NodeCommand};
use crate::hil::stats::Recorder;
use crate::hil::udp::UdpLink;
use crate::hil::{HilLink, LinkOptions, Wake, DEFAULT_WAKE};
use crate::params::Params;
use crate::plant::PlantKind;
use crate::realtime::affinity;
use crate::sim::closed_loop::{self, Scenario};
use crate::sim::link::ControllerLink;
use fip_shared::ControllerMode;
use serde_json::{json, Map, Value};
use std::time::{Duration, Instant};

/// Round trips (ns) of `n` exchanges after `warmup` untimed ones.
fn time_exchanges(link: &mut dyn ControllerLink, warmup: u32, n: u32) -> anyhow::Result<Vec<f64>> {
    let mut out = Vec::with_capacity(n as usize);
    for k in 0..warmup + n {
        let s = synthetic_sample(k);
        let t0 = Instant::now();
        let cmd = link
            .exchange(&s)
            .map_err(|e| anyhow::anyhow!("bench exchange {k}: {e}"))?;
        let dt = t0.elapsed().as_nanos() as f64;
        anyhow::ensure!(
            cmd.seq == k,
            "bench: command {} answers sample {k}",
            cmd.seq
        );
        if k >= warmup {
            out.push(dt);
        }
    }
    Ok(out)
}

fn bench_prefix() -> String {
    format!("fipbench{}_", std::process::id())
}

/// iceoryx2 round trips to an echo node (a `host-sim controller --echo` child process).
pub fn iceoryx2_round_trips(wake: Wake, warmup: u32, n: u32) -> anyhow::Result<Percentiles> {
    let service = format!("fip/bench/{}/{}", std::process::id(), wake.name());
    let prefix = bench_prefix();
    let mut node = NodeCommand::this_exe(&service, &prefix, ControllerMode::Coordinated)?;
    node.echo = true;
    let mut opts = LinkOptions::lockstep(&service, &prefix, wake);
    opts.expected_samples = (warmup + n) as usize;
    let mut link = HilLink::spawn_and_connect(node, opts)?;
    let mut v = time_exchanges(&mut link, warmup, n)?;
    Ok(Percentiles::of(&mut v))
}

/// UDP loopback round trips to an echo node (`host-sim controller --udp-peer ...`).
pub fn udp_round_trips(wake: Wake, warmup: u32, n: u32) -> anyhow::Result<Percentiles> {
    let mut link = UdpLink::bind(wake)?;
    let exe = std::env::current_exe()?;
    let mut args = vec![
        "controller".to_string(),
        "--udp-peer".into(),
        link.local_addr()?.to_string(),
        "--wake".into(),
        wake.name().into(),
    ];
    // Pinned like the iceoryx2 link (HilLink::spawn_and_connect) with the same strategy.
    let pair = (wake == Wake::BusyPoll).then(affinity::pair).flatten();
    let _pin = match pair {
        Some((plant, node)) => {
            args.extend(["--cpu".to_string(), node.to_string()]);
            Some(affinity::Pin::to(plant)?)
        }
        None => None,
    };
    let _child = spawn_exe(&exe, &args)?;
    link.accept(Duration::from_secs(10))?;
    let mut v = time_exchanges(&mut link, warmup, n)?;
    link.end();
    Ok(Percentiles::of(&mut v))
}

/// Simulated time over wall time of the paper's coordinated run (nominal plant, 10 degrees,
/// `duration_s`) closed over iceoryx2 in lockstep, plant integration included: the median (and
/// the range) over `runs` runs, each with a fresh controller node (its start-up not timed).
pub fn lockstep_realtime_factor(duration_s: f64, runs: u32) -> anyhow::Result<(f64, f64, f64)> {
    let scn = Scenario {
        mode: ControllerMode::Coordinated,
        plant: PlantKind::Flexible,
        params: Params::nominal(),
        theta0_rad: 10f64.to_radians(),
        duration_s,
        stop_on_divergence: true,
        events: Default::default(),
    };
    let mut factors = Vec::with_capacity(runs as usize);
    for r in 0..runs.max(1) {
        let service = format!("fip/bench/{}/lockstep{r}", std::process::id());
        let prefix = bench_prefix();
        let node = NodeCommand::this_exe(&service, &prefix, scn.mode)?;
        let mut opts = LinkOptions::lockstep(&service, &prefix, DEFAULT_WAKE);
        opts.expected_samples = scn.periods() as usize + 1;
        let mut link = HilLink::spawn_and_connect(node, opts)?;
        let t0 = Instant::now();
        let result = closed_loop::run(&scn, &mut link)?;
        let wall_s = t0.elapsed().as_secs_f64();
        if let Some(e) = result.link_error {
            anyhow::bail!("lockstep bench run {r}: {e}");
        }
        factors.push(duration_s / wall_s);
    }
    let p = Percentiles::of(&mut factors);
    Ok((p.p50, factors[0], p.max))
}

/// CPU cost (ns) of one send + receive + verify of a sample frame within one thread: what
/// iceoryx2 itself costs, without the core-to-core transfer a round trip adds.
pub fn send_receive_same_thread(warmup: usize, n: usize) -> anyhow::Result<Percentiles> {
    use crate::hil::frame::{Frame, SampleFrame};
    use crate::hil::services::{create_node, iox_config, DomainGuard, Services};
    let config = iox_config(&bench_prefix())?;
    let _domain = DomainGuard::new(&config);
    let node = create_node(&config, "cost")?;
    let svc = Services::open(&node, &format!("fip/bench/{}/cost", std::process::id()))?;
    let err = |e: &dyn std::fmt::Debug| anyhow::anyhow!("iceoryx2: {e:?}");
    let publisher = svc
        .sample
        .publisher_builder()
        .create()
        .map_err(|e| err(&e))?;
    let subscriber = svc
        .sample
        .subscriber_builder()
        .create()
        .map_err(|e| err(&e))?;
    let mut frame = SampleFrame::default();
    frame.seal();
    let mut failed = None;
    let mut v = super::time_batches(warmup, n / 64, 64, || {
        let sent = publisher
            .loan_uninit()
            .map(|s| s.write_payload(frame))
            .map_err(|e| format!("{e:?}"))
            .and_then(|s| s.send().map_err(|e| format!("{e:?}")));
        match (sent, subscriber.receive()) {
            (Ok(_), Ok(Some(s))) if s.payload().verify() => {}
            (sent, got) => {
                failed = Some(format!(
                    "send {sent:?}, receive {:?}",
                    got.map(|g| g.is_some())
                ))
            }
        }
    });
    if let Some(f) = failed {
        anyhow::bail!("send/receive benchmark failed: {f}");
    }
    Ok(Percentiles::of(&mut v))
}

/// Interruptions of a spinning, pinned thread on `cpu` over `duration`: how often its clock
/// jumps by more than [`GAP_NS`] between two reads (the core was taken away: a timer tick, an
/// interrupt, the hypervisor) and by how much. Any exchange such a gap falls into is slow by
/// that much, whatever the link, so this sets the floor of both links' tails: a round trip of
/// `t` ns is hit with a probability of about `per_s * t * 1e-9` per core.
pub fn interruptions(cpu: usize, duration: Duration) -> anyhow::Result<(f64, Percentiles)> {
    let _pin = affinity::Pin::to(cpu)?;
    let mut gaps = Recorder::with_capacity(1 << 16);
    let start = Instant::now();
    let mut last = start;
    loop {
        let now = Instant::now();
        let gap = now.duration_since(last).as_nanos() as f64;
        if gap > GAP_NS {
            gaps.push(gap);
        }
        last = now;
        if now.duration_since(start) >= duration {
            break;
        }
    }
    let per_s = gaps.len() as f64 / start.elapsed().as_secs_f64();
    Ok((per_s, gaps.percentiles_ns()))
}

/// A clock jump counted by [`interruptions`] (ns): far above two back-to-back clock reads.
pub const GAP_NS: f64 = 2_000.0;

fn ns(p: &Percentiles) -> Value {
    json!({ "p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max })
}

/// Adds this part's figures to `out`.
pub fn collect(quick: bool, out: &mut Map<String, Value>) -> anyhow::Result<()> {
    let (warmup, n) = if quick {
        (500, 5_000)
    } else {
        (5_000, 100_000)
    };
    let mut by_wake = Map::new();
    let mut chosen = None;
    for wake in [Wake::BusyPoll, Wake::Event] {
        let ice = iceoryx2_round_trips(wake, warmup, n)?;
        let udp = udp_round_trips(wake, warmup, n)?;
        by_wake.insert(
            wake.name().into(),
            json!({
                "iceoryx2": ns(&ice),
                "udp": ns(&udp),
                "udp_over_iceoryx2": {"p50": udp.p50 / ice.p50, "p999": udp.p999 / ice.p999},
            }),
        );
        if wake == DEFAULT_WAKE {
            chosen = Some((ice, udp));
        }
    }
    let (ice, udp) = chosen.expect("DEFAULT_WAKE is one of the strategies measured");
    out.insert(
        "round_trip_ns".into(),
        json!({ "iceoryx2": ns(&ice), "udp": ns(&udp), "wake": DEFAULT_WAKE.name(), "samples": n }),
    );
    out.insert(
        "round_trip_udp_over_iceoryx2".into(),
        json!({ "p50": udp.p50 / ice.p50, "p999": udp.p999 / ice.p999 }),
    );
    out.insert("round_trip_ns_by_wake".into(), Value::Object(by_wake));
    let cost = send_receive_same_thread(warmup as usize, n as usize)?;
    out.insert(
        "iceoryx2_send_receive_same_thread_ns".into(),
        json!({ "p50": cost.p50, "p99": cost.p99 }),
    );
    let probe = Duration::from_millis(if quick { 200 } else { 1000 });
    let mut noise = Map::new();
    for cpu in affinity::pair().map_or_else(|| vec![0], |(a, b)| vec![a, b]) {
        let (per_s, gaps) = interruptions(cpu, probe)?;
        noise.insert(
            format!("cpu{cpu}"),
            json!({ "per_s": per_s, "gap_ns": ns(&gaps) }),
        );
    }
    out.insert("spinning_core_interruptions".into(), Value::Object(noise));
    let (duration_s, runs) = if quick { (2.0, 3) } else { (10.0, 5) };
    let (median, min, max) = lockstep_realtime_factor(duration_s, runs)?;
    out.insert("lockstep_realtime_factor".into(), json!(median));
    out.insert(
        "lockstep_realtime_factor_range".into(),
        json!({ "min": min, "max": max, "runs": runs, "duration_s": duration_s }),
    );
    out.insert(
        "lockstep_realtime_factor_scope".into(),
        json!("the paper's coordinated run (flexible plant, 10 deg) over iceoryx2 in lockstep, plant integration included"),
    );
    Ok(())
}
