//! The live telemetry stream: what a subscriber receives during a lockstep HIL run is what
//! run.csv has at the same times, every record arrives (or its loss is counted), a slow reader
//! never slows the run (its queue loses the oldest records), `host-sim watch --plain` shows the
//! same values, and nothing of iceoryx2 is left behind.

use fip_host_sim::telemetry::{
    LiveRecord, Poll, TelemetryPublisher, TelemetrySubscriber, FLAG_END, MAX_BUFFER,
};
use fip_tests::{host_sim_bin, iox_leftovers, out_dir, summary, unique_rig, Proc};
use std::collections::HashMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// run.csv: its header, its rows as f64 keyed by the bits of t, and its rows as text.
struct Csv(Vec<String>, HashMap<u64, Vec<f64>>, Vec<Vec<String>>);

fn read_csv(dir: &std::path::Path) -> Csv {
    let text = std::fs::read_to_string(dir.join("run.csv")).expect("run.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut by_t = HashMap::new();
    let mut raw = Vec::new();
    for l in lines {
        let fields: Vec<String> = l.split(',').map(str::to_string).collect();
        let v: Vec<f64> = fields.iter().map(|f| f.parse().unwrap()).collect();
        by_t.insert(v[0].to_bits(), v);
        raw.push(fields);
    }
    Csv(header, by_t, raw)
}

/// The record's value for run.csv's column `name`.
fn column(r: &LiveRecord, name: &str) -> f64 {
    match name {
        "t_s" => r.t_s,
        "x_m" => r.x_m,
        "theta_rad" => r.theta_rad,
        "xdot_m_s" => r.xdot_m_s,
        "thetadot_rad_s" => r.thetadot_rad_s,
        "tip_w_m" => r.tip_w_m,
        "y1_m" => r.y1_m,
        "y2_rad" => r.y2_rad,
        "y3_m_s2" => r.y3_m_s2,
        "u1_v" => r.u1_v,
        "u2_n" => r.u2_n,
        "energy_j" => r.energy_j,
        "x_ref_m" => r.x_ref_m,
        "theta_ref_rad" => r.theta_ref_rad,
        "y3_ref_m_s2" => r.y3_ref_m_s2,
        "u_ad1" => r.u_ad1,
        "u_ad2" => r.u_ad2,
        "norm_m" => r.norm_m,
        "norm_n" => r.norm_n,
        other => panic!("run.csv column {other} not in the record"),
    }
}

fn drain(sub: &mut TelemetrySubscriber, into: &mut Vec<LiveRecord>) -> bool {
    loop {
        match sub.poll().unwrap() {
            Poll::Record(r, _) => {
                let end = r.is_end();
                into.push(r);
                if end {
                    return true;
                }
            }
            Poll::Empty | Poll::PublisherGone => return false,
        }
    }
}

const EVERY: u64 = 5;
const DURATION_S: f64 = 6.0;

#[test]
fn a_lockstep_run_streams_what_run_csv_has_and_a_slow_reader_loses_only_the_oldest() {
    let (service, prefix) = unique_rig("watch");
    let stream = format!("{service}/telemetry");
    let out = out_dir("watch");
    let periods = (DURATION_S / fip_shared::SAMPLE_PERIOD_S).round() as u64;
    // One record per EVERY periods, k = 0 ..= periods, then the end record.
    let total = periods / EVERY + 1 + 1;
    assert!(total as usize <= MAX_BUFFER);
    {
        // Subscribed before the run starts, so the run's first record is already queued for
        // them: `full` has room for the whole run and drains it as it comes; `slow` has room
        // for 4, takes one record early, then nothing until the run is over.
        let mut full = TelemetrySubscriber::create(&stream, &prefix, MAX_BUFFER).unwrap();
        let mut slow = TelemetrySubscriber::create(&stream, &prefix, 4).unwrap();
        assert_eq!(slow.buffer_size(), 4);
        let mut plant = Proc(Some(
            Command::new(host_sim_bin())
                .args(["hil", "--controller", "coordinated", "--mode", "lockstep"])
                .args(["--duration", &DURATION_S.to_string()])
                .args(["--service", &service, "--iox-prefix", &prefix])
                .args(["--telemetry-every", &EVERY.to_string()])
                .arg("--out")
                .arg(&out)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        ));
        let mut got = Vec::new();
        let mut slow_got = Vec::new();
        let until = Instant::now() + Duration::from_secs(120);
        let mut ended = false;
        while !ended {
            assert!(Instant::now() < until, "no end record within 120 s");
            if slow_got.is_empty() {
                if let Poll::Record(r, _) = slow.poll().unwrap() {
                    slow_got.push(r);
                }
            }
            let exited = plant.0.as_mut().unwrap().try_wait().unwrap().is_some();
            ended = drain(&mut full, &mut got);
            if exited {
                break;
            }
            // A poll: the deadline around it only catches a hang.
            std::thread::sleep(Duration::from_millis(1));
        }
        let o = plant.wait(Duration::from_secs(60));
        assert!(
            o.status.success(),
            "hil failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(ended, "the end record came");
        drain(&mut slow, &mut slow_got);

        // Every record, in order, none lost: seq 0, 1, 2, ..., k = EVERY seq.
        assert_eq!(full.lost, 0);
        assert_eq!(got.len() as u64, total, "records received");
        for (i, r) in got.iter().enumerate() {
            assert_eq!(r.seq, i as u64);
            assert_eq!(r.periods, periods);
            assert_eq!(r.every as u64, EVERY);
            assert_eq!(r.link_name(), "hil");
        }
        let (end, recs) = got.split_last().unwrap();
        assert_eq!(end.flags & FLAG_END, FLAG_END);
        assert!(recs.iter().all(|r| !r.is_end()));
        for r in recs {
            assert_eq!(r.k, EVERY * r.seq);
            // Lockstep: period k is the (k+1)-th exchange, every one answered.
            assert_eq!(r.counters.exchanged, r.k + 1);
            assert_eq!(
                r.counters.misses + r.counters.overruns + r.counters.late_commands,
                0
            );
        }
        assert_eq!(end.counters.exchanged, periods + 1);

        // The same values as run.csv's row at the same t, to the bit (CSV keeps the shortest
        // round-trip form of each f64).
        let Csv(header, by_t, _) = read_csv(&out);
        assert!(header.len() >= 19, "{header:?}");
        for r in recs {
            let row = by_t
                .get(&r.t_s.to_bits())
                .unwrap_or_else(|| panic!("no run.csv row at t = {}", r.t_s));
            for (i, name) in header.iter().enumerate() {
                assert_eq!(
                    column(r, name).to_bits(),
                    row[i].to_bits(),
                    "{name} at t = {}: stream {} vs run.csv {}",
                    r.t_s,
                    column(r, name),
                    row[i]
                );
            }
            assert!(r.q.iter().all(|q| q.is_finite()));
        }
        let nominal_modes = fip_host_sim::Params::nominal().beam.modes as u32;
        assert_eq!(recs[0].n_modes, nominal_modes);
        assert!(recs.iter().any(|r| r.q[0] != 0.0), "modal coordinates move");
        // The end record repeats the last period's values.
        let last = recs.last().unwrap();
        assert_eq!(last.k, periods);
        assert_eq!(
            (end.t_s, end.x_m, end.norm_m),
            (last.t_s, last.x_m, last.norm_m)
        );

        // The slow reader: its early record, then its queue's newest 4 (the oldest were
        // overwritten while the run went on); the jump between them is counted as lost.
        assert!(slow_got.len() >= 2, "{slow_got:?}");
        let first = slow_got[0].seq;
        let tail: Vec<u64> = slow_got[1..].iter().map(|r| r.seq).collect();
        assert_eq!(tail, (total - 4..total).collect::<Vec<_>>());
        assert_eq!(slow.received, 5);
        assert_eq!(slow.lost, (total - 4) - (first + 1));
        assert_eq!(slow.received + slow.lost, total - first);

        let s = summary(&out);
        assert_eq!(s["telemetry"]["published"], total);
        assert_eq!(s["telemetry"]["dropped"], 0);
        assert_eq!(s["telemetry"]["service"], stream.as_str());
    }
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn watch_plain_prints_the_run_csv_values_and_ends_with_the_run() {
    let (service, prefix) = unique_rig("watchcli");
    let stream = format!("{service}/telemetry");
    let out = out_dir("watchcli");
    let watch = Proc(Some(
        Command::new(host_sim_bin())
            .args(["watch", &stream, "--iox-prefix", &prefix, "--plain"])
            .args(["--wait-s", "60", "--buffer", "1024"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    let o = Command::new(host_sim_bin())
        .args(["hil", "--controller", "decentralized", "--duration", "2"])
        .args(["--service", &service, "--iox-prefix", &prefix])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "hil: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let w = watch.wait(Duration::from_secs(30));
    let text = String::from_utf8_lossy(&w.stdout);
    assert!(
        w.status.success(),
        "watch: {}",
        String::from_utf8_lossy(&w.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    let last = lines.last().expect("watch printed lines");
    assert!(last.starts_with("end verdict=completed seq=101 "), "{last}");
    let Csv(header, _, raw) = read_csv(&out);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let field = |line: &str, key: &str| -> String {
        line.split(' ')
            .find_map(|kv| kv.strip_prefix(&format!("{key}=")).map(str::to_string))
            .unwrap()
    };
    let recs: Vec<&&str> = lines.iter().filter(|l| l.starts_with("rec ")).collect();
    // It may have attached after the first records went out, never later than the middle.
    assert!(recs.len() >= 50, "{} records", recs.len());
    for line in recs {
        let k: usize = field(line, "k").parse().unwrap();
        assert_eq!(k % 10, 0, "default decimation is 10 periods");
        let row = &raw[k];
        for (key, name) in [
            ("t", "t_s"),
            ("x", "x_m"),
            ("theta", "theta_rad"),
            ("y3", "y3_m_s2"),
            ("u1", "u1_v"),
            ("u2", "u2_n"),
            ("norm_m", "norm_m"),
        ] {
            assert_eq!(field(line, key), row[col(name)], "{key} at k = {k}");
        }
    }
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left: {left:?}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn watch_names_a_missing_service_and_a_subscriber_sees_the_publisher_vanish() {
    let (service, prefix) = unique_rig("watchgone");
    let stream = format!("{service}/telemetry");
    let o = Command::new(host_sim_bin())
        .args(["watch", &stream, "--iox-prefix", &prefix, "--wait-s", "0.3"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no telemetry service"), "{err}");

    {
        let publisher = TelemetryPublisher::open(&stream, &prefix, 10, false).unwrap();
        let mut sub =
            TelemetrySubscriber::attach(&stream, &prefix, 8, Duration::from_secs(1)).unwrap();
        let until = Instant::now() + Duration::from_secs(2);
        while publisher.subscribers() != 1 {
            assert!(
                Instant::now() < until,
                "the publisher never saw its subscriber"
            );
            // A poll: the deadline around it only catches a hang.
            std::thread::sleep(Duration::from_millis(5));
        }
        // Alive: nothing to read, not gone.
        let until = Instant::now() + Duration::from_millis(300);
        while Instant::now() < until {
            assert_eq!(sub.poll().unwrap(), Poll::Empty);
            // A poll: the deadline around it only catches a hang.
            std::thread::sleep(Duration::from_millis(10));
        }
        drop(publisher);
        let until = Instant::now() + Duration::from_secs(2);
        loop {
            match sub.poll().unwrap() {
                Poll::PublisherGone => break,
                Poll::Empty => assert!(Instant::now() < until, "the publisher's exit unseen"),
                Poll::Record(r, _) => panic!("no record was published: {r:?}"),
            }
            // A poll: the deadline around it only catches a hang.
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let left = iox_leftovers(&prefix);
    assert!(left.is_empty(), "iceoryx2 resources left: {left:?}");
}
