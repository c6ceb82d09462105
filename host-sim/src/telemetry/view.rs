//! `host-sim watch`'s text: the rolling dashboard (sparklines of the last seconds and the
//! counters) and the one-line-per-record plain form. Pure functions of the records received,
//! so that the same text is what the terminal shows and what `--snapshot FILE` writes.

use super::record::*;
use fip_shared::ControllerMode;
use std::collections::VecDeque;
use std::fmt::Write;

/// The eight heights of a sparkline cell.
const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];

/// What the dashboard remembers of a stream.
#[derive(Clone, Debug)]
pub struct WatchState {
    /// The service watched.
    pub service: String,
    /// The last records, oldest first (at most `capacity`).
    pub history: VecDeque<LiveRecord>,
    /// How many records the history keeps (one sparkline cell each).
    pub capacity: usize,
    /// Records received.
    pub received: u64,
    /// Records lost (jumps in seq).
    pub lost: u64,
    /// The end record, once it came.
    pub end: Option<LiveRecord>,
    /// The publisher vanished without an end record.
    pub publisher_gone: bool,
}

impl WatchState {
    /// An empty state for `service`, keeping `capacity` records.
    pub fn new(service: &str, capacity: usize) -> Self {
        Self {
            service: service.to_string(),
            history: VecDeque::with_capacity(capacity.max(1)),
            capacity: capacity.max(1),
            received: 0,
            lost: 0,
            end: None,
            publisher_gone: false,
        }
    }

    /// Takes a record (and the records lost before it).
    pub fn push(&mut self, r: LiveRecord, lost: u64) {
        self.received += 1;
        self.lost += lost;
        if r.is_end() {
            self.end = Some(r);
            return;
        }
        if self.history.len() == self.capacity {
            self.history.pop_front();
        }
        self.history.push_back(r);
    }

    /// The latest record (the end record once there).
    pub fn last(&self) -> Option<&LiveRecord> {
        self.end.as_ref().or(self.history.back())
    }
}

/// `values` as a sparkline of `width` cells scaled to their range: one value per cell, or, when
/// there are more values than cells, the mean of consecutive groups of them (oldest first).
pub fn sparkline(values: &[f64], width: usize) -> String {
    let width = width.max(1);
    let group = values.len().div_ceil(width).max(1);
    let cells: Vec<f64> = values
        .rchunks(group)
        .rev()
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect();
    let v = &cells[cells.len().saturating_sub(width)..];
    let (lo, hi) = range(v);
    let mut s = String::with_capacity(width * 3);
    for _ in v.len()..width {
        s.push(' ');
    }
    for &x in v {
        let i = if hi > lo {
            (((x - lo) / (hi - lo)) * 7.0).round().clamp(0.0, 7.0) as usize
        } else {
            3
        };
        s.push(BARS[i]);
    }
    s
}

/// `x` with 3 significant digits, signed, in at most 9 characters.
pub fn sig3(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x:+.3}");
    }
    let e = x.abs().log10().floor() as i32;
    if (-3..4).contains(&e) {
        let decimals = (2 - e).max(0) as usize;
        format!("{x:+.decimals$}")
    } else {
        format!("{x:+.2e}")
    }
}

fn range(v: &[f64]) -> (f64, f64) {
    v.iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}

fn mode_name(code: u32) -> &'static str {
    ControllerMode::from_code(code).map_or("?", |m| m.name())
}

/// How an end record says the run ended.
pub fn end_verdict(r: &LiveRecord) -> &'static str {
    if r.flags & FLAG_DIVERGED != 0 {
        "diverged"
    } else if r.flags & FLAG_ABORTED != 0 {
        "aborted (link failed)"
    } else if r.flags & FLAG_INTERRUPTED != 0 {
        "interrupted"
    } else {
        "completed"
    }
}

/// A plotted line: name, unit, its value in a record.
type Series = (&'static str, &'static str, fn(&LiveRecord) -> f64);

/// The dashboard, `width` columns wide (plain text, no escape codes).
pub fn render(st: &WatchState, width: usize) -> String {
    let width = width.clamp(60, 200);
    let mut out = String::new();
    let Some(last) = st.last() else {
        let _ = writeln!(out, "host-sim watch {}: waiting for records...", st.service);
        return out;
    };
    let period_s = fip_shared::SAMPLE_PERIOD_S;
    let _ = writeln!(
        out,
        "host-sim watch {} | {} | {} | {} | t {:.3} / {:.3} s | {} records, {} lost | a record every {} periods ({:.0} Hz)",
        st.service,
        last.link_name(),
        mode_name(last.mode),
        if last.flags & FLAG_REALTIME != 0 { "realtime" } else { "as fast as the link" },
        last.t_s,
        last.periods as f64 * period_s,
        st.received,
        st.lost,
        last.every,
        1.0 / (f64::from(last.every.max(1)) * period_s),
    );
    let span_s = st.history.len() as f64 * f64::from(last.every.max(1)) * period_s;
    let _ = writeln!(
        out,
        "last {span_s:.1} s; each line scaled to its own [min, max]"
    );
    let label = 42;
    let cells = width.saturating_sub(label + 1);
    let series: [Series; 7] = [
        ("theta", "rad", |r| r.theta_rad),
        ("x", "m", |r| r.x_m),
        ("y3", "m/s2", |r| r.y3_m_s2),
        ("u1", "V", |r| r.u1_v),
        ("u2", "N", |r| r.u2_n),
        ("||M||", "", |r| r.norm_m),
        ("u_ad1", "V", |r| r.u_ad1),
    ];
    let mut values = Vec::with_capacity(st.history.len());
    for (name, unit, f) in series {
        values.clear();
        values.extend(st.history.iter().map(f));
        let (lo, hi) = range(&values);
        let now = f(last);
        let head = format!(
            "{name:<6}{:>9} {unit:<4} [{}, {}]",
            sig3(now),
            sig3(lo),
            sig3(hi)
        );
        let _ = writeln!(
            out,
            "{head:<label$} {}",
            sparkline(&values, cells),
            label = label
        );
    }
    let q: Vec<String> = last
        .q
        .iter()
        .take((last.n_modes as usize).min(MODAL))
        .map(|v| format!("{v:+.2e}"))
        .collect();
    let _ = writeln!(
        out,
        "now: x {:+.4} m, theta {:+.4} rad, xdot {:+.3} m/s, thetadot {:+.3} rad/s, tip w {:+.2e} m, q [{}]",
        last.x_m,
        last.theta_rad,
        last.xdot_m_s,
        last.thetadot_rad_s,
        last.tip_w_m,
        q.join(", ")
    );
    let _ = writeln!(
        out,
        "     y1 {:+.4} m, y2 {:+.4} rad, y3 {:+.3} m/s2; u1 {:+.3} V, u2 {:+.3} N; u_ad1 {:+.3} V, u_ad2 {:+.3} N, ||M|| {:.3}, ||N|| {:.3}",
        last.y1_m, last.y2_rad, last.y3_m_s2, last.u1_v, last.u2_n, last.u_ad1, last.u_ad2,
        last.norm_m, last.norm_n
    );
    let c = &last.counters;
    let _ = writeln!(
        out,
        "link: {} periods, {} controller misses, {} plant overruns ({} missed on them), {} without a controller, {} late, {} foreign, {} reconnects, {} refused; controller refused {} samples",
        c.exchanged, c.misses, c.overruns, c.misses_on_overrun, c.absent_periods,
        c.late_commands, c.foreign_frames, c.reconnects, c.refused, last.faults
    );
    if c.resends + c.nacks + c.bad_frames > 0 {
        let _ = writeln!(
            out,
            "pil: {} resends, {} NACKs, {} bad frames",
            c.resends, c.nacks, c.bad_frames
        );
    }
    match (&st.end, st.publisher_gone) {
        (Some(e), _) => {
            let _ = writeln!(out, "run ended: {} at t = {:.3} s", end_verdict(e), e.t_s);
        }
        (None, true) => {
            let _ = writeln!(
                out,
                "the publisher is gone without an end record (run killed?)"
            );
        }
        (None, false) => {
            let _ = writeln!(out, "q or Ctrl-C quits");
        }
    }
    out
}

/// One line per record for `--plain`: `key=value` pairs, floats in their shortest round-trip
/// form (the same text run.csv has for the same f64).
pub fn plain_line(r: &LiveRecord, lost: u64) -> String {
    let c = &r.counters;
    let kind = if r.is_end() {
        format!(
            "end verdict={}",
            end_verdict(r).split(' ').next().unwrap_or("?")
        )
    } else {
        "rec".to_string()
    };
    format!(
        "{kind} seq={} lost={lost} k={} t={} x={} theta={} xdot={} thetadot={} tip_w={} \
         q1={} q2={} y1={} y2={} y3={} u1={} u2={} u_ad1={} u_ad2={} norm_m={} norm_n={} \
         exchanged={} misses={} overruns={} misses_on_overrun={} absent={} late={} foreign={} \
         reconnects={} refused={} faults={} status={} link={} mode={}",
        r.seq,
        r.k,
        r.t_s,
        r.x_m,
        r.theta_rad,
        r.xdot_m_s,
        r.thetadot_rad_s,
        r.tip_w_m,
        r.q[0],
        r.q[1],
        r.y1_m,
        r.y2_rad,
        r.y3_m_s2,
        r.u1_v,
        r.u2_n,
        r.u_ad1,
        r.u_ad2,
        r.norm_m,
        r.norm_n,
        c.exchanged,
        c.misses,
        c.overruns,
        c.misses_on_overrun,
        c.absent_periods,
        c.late_commands,
        c.foreign_frames,
        c.reconnects,
        c.refused,
        r.faults,
        r.status,
        r.link_name(),
        mode_name(r.mode),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparklines_scale_to_their_range_and_pad_on_the_left() {
        assert_eq!(sparkline(&[0.0, 1.0, 0.5], 5), "  ▁█▅");
        assert_eq!(sparkline(&[2.0, 2.0], 2), "▄▄");
        // More values than cells: means of pairs (0.5, 2.5).
        assert_eq!(sparkline(&[0.0, 1.0, 2.0, 3.0], 2), "▁█");
        assert_eq!(sparkline(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 3), "▁▅█");
        assert_eq!(sig3(0.000123456), "+1.23e-4");
        assert_eq!(sig3(-0.0123456), "-0.0123");
        assert_eq!(sig3(32.66), "+32.7");
    }

    #[test]
    fn the_dashboard_shows_the_latest_values_and_the_end() {
        let mut st = WatchState::new("fip/hil/telemetry", 10);
        for k in 0..20u64 {
            st.push(
                LiveRecord {
                    magic: TELEMETRY_MAGIC,
                    version: TELEMETRY_VERSION,
                    seq: k,
                    k: k * 10,
                    periods: 1000,
                    every: 10,
                    t_s: k as f64 * 0.02,
                    theta_rad: 0.001 * k as f64,
                    mode: ControllerMode::Coordinated as u32,
                    link: link_bytes("hil"),
                    ..Default::default()
                },
                u64::from(k == 5),
            );
        }
        assert_eq!(st.history.len(), 10);
        let text = render(&st, 100);
        assert!(text.contains("hil | coordinated"), "{text}");
        assert!(text.contains("20 records, 1 lost"), "{text}");
        assert!(
            text.contains("theta   +0.0190 rad  [+0.0100, +0.0190]"),
            "{text}"
        );
        let mut end = *st.last().unwrap();
        end.flags = FLAG_END | FLAG_DIVERGED;
        st.push(end, 0);
        assert!(render(&st, 100).contains("run ended: diverged at t = 0.380 s"));
        assert!(plain_line(&end, 0).starts_with("end verdict=diverged seq=19 "));
    }
}
