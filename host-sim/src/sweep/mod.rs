//! Robustness maps: the nominal controller (designed once, on the nominal plant) run on a grid or
//! a seeded Monte Carlo sample of plants and tilts, for several controller modes.
//!
//! The work is a list of points (plant parameters and tilt) in a fixed order, each run for every
//! requested mode. A point's values depend only on the spec and its index (Monte Carlo draws come
//! from a generator seeded with (seed, index)), so the rows, and the bytes of `sweep.csv`, do not
//! depend on the number of jobs or on sharding: shard K of N runs the points with
//! index mod N = K - 1, and [`merge`] puts shards back in index order.

pub mod heatmap;

use crate::params::Params;
use crate::plant::PlantKind;
use crate::sim::closed_loop::{self, Events, Scenario};
use crate::sim::linear_loop;
use anyhow::{bail, Context, Result};
use fip_shared::ControllerMode;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;

/// The key that sets the initial tilt rather than a plant parameter.
pub const TILT_KEY: &str = "theta0_deg";

/// One swept quantity: a parameter key of the TOML file (e.g. `beam.ei_nm2`) or [`TILT_KEY`].
#[derive(Clone, Debug, PartialEq)]
pub enum Axis {
    /// `key=lo:hi:n`: n values evenly spaced from lo to hi (both included).
    Grid {
        /// The key.
        key: String,
        /// The values, in order.
        values: Vec<f64>,
    },
    /// `key=lo:hi`: uniform in [lo, hi) (Monte Carlo).
    Uniform {
        /// The key.
        key: String,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
}

impl Axis {
    /// The key.
    pub fn key(&self) -> &str {
        match self {
            Axis::Grid { key, .. } | Axis::Uniform { key, .. } => key,
        }
    }

    /// Parses `key=lo:hi:n` (grid, n >= 1; n = 1 takes lo).
    pub fn parse_grid(s: &str) -> Result<Self> {
        let (key, range) = split_key(s)?;
        let parts: Vec<&str> = range.split(':').collect();
        let [lo, hi, n] = parts[..] else {
            bail!("--grid {s}: expected key=lo:hi:n");
        };
        let (lo, hi) = (number(s, lo)?, number(s, hi)?);
        let n: usize = n
            .parse()
            .ok()
            .filter(|&n| (1..=1000).contains(&n))
            .with_context(|| format!("--grid {s}: n must be a whole number from 1 to 1000"))?;
        let values = (0..n)
            .map(|i| {
                if n == 1 {
                    lo
                } else {
                    // Rounded to 12 significant digits: 0.05 + 0.15 * 2/3 is 0.15, not
                    // 0.15000000000000002, in the file and in the parameters run.
                    let v = lo + (hi - lo) * i as f64 / (n - 1) as f64;
                    format!("{v:.11e}").parse().unwrap_or(v)
                }
            })
            .collect();
        Ok(Axis::Grid { key, values })
    }

    /// Parses `key=lo:hi` (uniform).
    pub fn parse_uniform(s: &str) -> Result<Self> {
        let (key, range) = split_key(s)?;
        let parts: Vec<&str> = range.split(':').collect();
        let [lo, hi] = parts[..] else {
            bail!("--uniform {s}: expected key=lo:hi");
        };
        let (lo, hi) = (number(s, lo)?, number(s, hi)?);
        if lo >= hi {
            bail!("--uniform {s}: lo must be below hi");
        }
        Ok(Axis::Uniform { key, lo, hi })
    }
}

fn split_key(s: &str) -> Result<(String, &str)> {
    let (key, range) = s
        .split_once('=')
        .with_context(|| format!("{s}: expected key=range"))?;
    if key.is_empty() {
        bail!("{s}: empty key");
    }
    Ok((key.to_string(), range))
}

fn number(whole: &str, s: &str) -> Result<f64> {
    s.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .with_context(|| format!("{whole}: '{s}' is not a finite number"))
}

/// What to sweep.
#[derive(Clone, Debug)]
pub struct Spec {
    /// The plant the points start from (the nominal one, or a parameter file's).
    pub base: Params,
    /// Grid axes (their product), or Monte Carlo axes (with `samples`).
    pub axes: Vec<Axis>,
    /// Monte Carlo: number of points and seed (None for a grid).
    pub monte_carlo: Option<(usize, u64)>,
    /// Tilt (deg) of the points whose axes do not set it.
    pub theta0_deg: f64,
    /// The modes run at every point.
    pub modes: Vec<ControllerMode>,
    /// Length of every run (s).
    pub duration_s: f64,
    /// The tip impulse and cart set-point step of every run (`--disturbance`, `--setpoint`).
    pub events: Events,
}

/// One point: the values of the axes, in the spec's axis order.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Index in the full sweep.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<f64>,
}

impl Spec {
    /// Checks the spec and every key once (on the base plant), so that a typo fails before any
    /// run, naming the key.
    pub fn check(&self) -> Result<()> {
        if self.modes.is_empty() {
            bail!("--controllers: give at least one controller");
        }
        if self.axes.is_empty() {
            bail!("give at least one --grid (or --uniform with --samples)");
        }
        let grid = self.axes.iter().any(|a| matches!(a, Axis::Grid { .. }));
        let uniform = self.axes.iter().any(|a| matches!(a, Axis::Uniform { .. }));
        match (self.monte_carlo, grid, uniform) {
            (None, _, true) => bail!("--uniform needs --samples N (and --seed S)"),
            (Some(_), true, _) => bail!("--grid and --samples do not mix: one sweep is either"),
            (Some((0, _)), _, _) => bail!("--samples must be at least 1"),
            _ => {}
        }
        let mut keys: Vec<&str> = self.axes.iter().map(Axis::key).collect();
        keys.sort_unstable();
        if let Some(w) = keys.windows(2).find(|w| w[0] == w[1]) {
            bail!("{} is swept twice", w[0]);
        }
        for a in &self.axes {
            if a.key() != TILT_KEY {
                // The key must exist and take a number; the value is the base plant's own.
                with_value(&self.base, a.key(), None)?;
            }
        }
        Ok(())
    }

    /// Number of points of the whole sweep.
    pub fn len(&self) -> usize {
        match self.monte_carlo {
            Some((n, _)) => n,
            None => self
                .axes
                .iter()
                .map(|a| match a {
                    Axis::Grid { values, .. } => values.len(),
                    Axis::Uniform { .. } => 1,
                })
                .product(),
        }
    }

    /// Whether the sweep has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The point with this index (the first axis varies slowest).
    pub fn point(&self, index: usize) -> Point {
        let values = match self.monte_carlo {
            Some((_, seed)) => {
                // One generator per point: the draw does not depend on which points run where.
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(index as u64);
                self.axes
                    .iter()
                    .map(|a| match a {
                        Axis::Uniform { lo, hi, .. } => rng.gen_range(*lo..*hi),
                        Axis::Grid { values, .. } => values[0],
                    })
                    .collect()
            }
            None => {
                let mut rest = index;
                let mut v = vec![0.0; self.axes.len()];
                for (i, a) in self.axes.iter().enumerate().rev() {
                    if let Axis::Grid { values, .. } = a {
                        v[i] = values[rest % values.len()];
                        rest /= values.len();
                    }
                }
                v
            }
        };
        Point { index, values }
    }

    /// The scenario of `point` in `mode`.
    pub fn scenario(&self, point: &Point, mode: ControllerMode) -> Result<Scenario> {
        let mut params = self.base.clone();
        let mut theta0_deg = self.theta0_deg;
        for (a, &v) in self.axes.iter().zip(&point.values) {
            if a.key() == TILT_KEY {
                theta0_deg = v;
            } else {
                params = with_value(&params, a.key(), Some(v))?;
            }
        }
        crate::sim::scenario::check_setpoint_travel(
            self.events.setpoint,
            params.limits.track_half_m,
        )?;
        Ok(Scenario {
            mode,
            plant: PlantKind::Flexible,
            params,
            theta0_rad: theta0_deg.to_radians(),
            duration_s: self.duration_s,
            stop_on_divergence: true,
            events: self.events,
        })
    }

    /// The header of `sweep.csv`.
    pub fn csv_header(&self) -> String {
        let mut h = String::from("point");
        for a in &self.axes {
            write!(h, ",{}", a.key()).unwrap();
        }
        h.push_str(",controller,diverged,divergence,diverged_at_s,rms_x_err_m,rms_theta_err_rad,rms_y3_m_s2,max_abs_u1_v,max_abs_u2_n,linear_max_real_1_s");
        // The events' response, only when the sweep has them (the columns of a plain sweep are
        // as they were).
        if self.events.setpoint.is_some() {
            h.push_str(",rms_x_setpoint_err_m,overshoot_pct,settling_after_s");
        }
        if self.events.disturbance.is_some() {
            h.push_str(",disturbance_peak_abs_theta_rad,theta_decay_after_s");
        }
        h.push('\n');
        h
    }
}

/// `params` with `key` set to `value` (or left as it is, for a check), validated as a
/// parameter file would be: an unknown key, a key that is not a number, or a value out of its
/// physical range is refused, naming the key.
pub fn with_value(params: &Params, key: &str, value: Option<f64>) -> Result<Params> {
    let mut table: toml::Table = params
        .to_toml_string()
        .parse()
        .context("parameters as TOML")?;
    let (path, last) = match key.rsplit_once('.') {
        Some((p, l)) => (p.split('.').collect::<Vec<_>>(), l),
        None => (Vec::new(), key),
    };
    let mut t = &mut table;
    for part in path {
        t = match t.get_mut(part) {
            Some(toml::Value::Table(sub)) => sub,
            _ => bail!("{key}: no such parameter table '{part}'"),
        };
    }
    let slot = t
        .get_mut(last)
        .with_context(|| format!("{key}: no such parameter"))?;
    let v = match (&*slot, value) {
        (toml::Value::Float(f), None) => *f,
        (toml::Value::Integer(i), None) => *i as f64,
        (toml::Value::Float(_), Some(v)) => v,
        (toml::Value::Integer(_), Some(v)) => {
            if v.fract() != 0.0 {
                bail!("{key} = {v}: this key takes a whole number");
            }
            v
        }
        _ => bail!("{key}: not a numeric parameter"),
    };
    *slot = match slot {
        toml::Value::Integer(_) => toml::Value::Integer(v as i64),
        _ => toml::Value::Float(v),
    };
    Params::from_toml_str(&table.to_string()).with_context(|| format!("{key} = {v}"))
}

/// One row of `sweep.csv` (without its line end), and whether the run diverged.
pub fn run_row(spec: &Spec, point: &Point, mode: ControllerMode) -> Result<(String, bool)> {
    let scn = spec.scenario(point, mode)?;
    let r = closed_loop::run(&scn, &mut scn.in_process_link())?;
    let lin = linear_loop::max_real_part(&scn.params, scn.plant, mode)?;
    let rep = &r.report;
    let mut row = point.index.to_string();
    for v in &point.values {
        write!(row, ",{v}")?;
    }
    let (kind, at) = match (rep.divergence, rep.diverged_at_s) {
        (Some(d), Some(t)) => (format!("{d:?}"), t.to_string()),
        _ => (String::new(), String::new()),
    };
    write!(
        row,
        ",{},{},{kind},{at},{},{},{},{},{},{lin}",
        mode.name(),
        rep.diverged,
        rep.rms_x_err_m,
        rep.rms_theta_err_rad,
        rep.rms_y3_m_s2,
        rep.max_abs_u1_v,
        rep.max_abs_u2_n,
    )?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    if let Some(sp) = r.events.as_ref().and_then(|e| e.setpoint.as_ref()) {
        write!(
            row,
            ",{},{},{}",
            sp.rms_x_setpoint_err_m,
            sp.overshoot_pct,
            opt(sp.settling_after_s)
        )?;
    }
    if let Some(dr) = r.events.as_ref().and_then(|e| e.disturbance.as_ref()) {
        write!(
            row,
            ",{},{}",
            dr.peak_abs_theta_rad,
            opt(dr.theta_decay_after_s)
        )?;
    }
    Ok((row, rep.diverged))
}

/// Shard `k` of `n` (1-based): the indices of the points it runs.
pub fn shard_points(len: usize, shard: (usize, usize)) -> Vec<usize> {
    let (k, n) = shard;
    (0..len).filter(|i| i % n == k - 1).collect()
}

/// Parses `K/N` (1 <= K <= N).
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (k, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s}: expected K/N"))?;
    let (k, n): (usize, usize) = (
        k.parse().with_context(|| format!("--shard {s}: K"))?,
        n.parse().with_context(|| format!("--shard {s}: N"))?,
    );
    if !(1 <= k && k <= n) {
        bail!("--shard {s}: need 1 <= K <= N");
    }
    Ok((k, n))
}

/// Merges the rows of shard CSVs (same header) into one, in point order: the same bytes as
/// the unsharded sweep. A (point, controller) pair found twice is refused.
pub fn merge(csvs: &[String]) -> Result<String> {
    let mut header: Option<&str> = None;
    let mut rows: Vec<(usize, usize, &str)> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (f, text) in csvs.iter().enumerate() {
        let mut lines = text.lines();
        let h = lines.next().context("an empty shard file")?;
        match header {
            None => header = Some(h),
            Some(prev) if prev != h => bail!("shards of different sweeps (headers differ)"),
            _ => {}
        }
        let mode_col = h
            .split(',')
            .position(|c| c == "controller")
            .context("no controller column")?;
        for (i, line) in lines.enumerate() {
            let cols: Vec<&str> = line.split(',').collect();
            let point: usize = cols[0]
                .parse()
                .with_context(|| format!("shard {}: bad row '{line}'", f + 1))?;
            let mode = cols.get(mode_col).copied().unwrap_or_default();
            if !seen.insert((point, mode.to_string())) {
                bail!("point {point} ({mode}) appears twice");
            }
            rows.push((point, i, line));
        }
    }
    // Points in order; within a shard a point's rows are contiguous, in the spec's mode order.
    rows.sort_by_key(|&(p, i, _)| (p, i));
    let mut out = String::from(header.context("no shard files")?);
    out.push('\n');
    for (_, _, line) in rows {
        out.push_str(line);
        out.push('\n');
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(axes: Vec<Axis>, mc: Option<(usize, u64)>) -> Spec {
        Spec {
            base: Params::nominal(),
            axes,
            monte_carlo: mc,
            theta0_deg: 10.0,
            modes: vec![ControllerMode::Decentralized],
            duration_s: 1.0,
            events: Events::NONE,
        }
    }

    #[test]
    fn grid_points_enumerate_the_product_first_axis_slowest() {
        let s = spec(
            vec![
                Axis::parse_grid("beam.ei_nm2=1:3:3").unwrap(),
                Axis::parse_grid("tip.mass_kg=0.05:0.2:4").unwrap(),
            ],
            None,
        );
        s.check().unwrap();
        assert_eq!(s.len(), 12);
        assert_eq!(s.point(0).values, vec![1.0, 0.05]);
        assert_eq!(s.point(1).values, vec![1.0, 0.1]);
        // 0.05 + 0.15 * 2/3 in f64 is 0.15000000000000002: the grid holds 0.15.
        assert_eq!(s.point(2).values, vec![1.0, 0.15]);
        assert_eq!(s.point(4).values, vec![2.0, 0.05]);
        assert_eq!(s.point(11).values, vec![3.0, 0.2]);
    }

    #[test]
    fn monte_carlo_draws_depend_only_on_seed_and_index() {
        let s = spec(
            vec![Axis::parse_uniform("beam.ei_nm2=1:3").unwrap()],
            Some((50, 7)),
        );
        s.check().unwrap();
        let a: Vec<_> = (0..50).map(|i| s.point(i)).collect();
        let b: Vec<_> = (0..50).rev().map(|i| s.point(i)).collect();
        assert!(a.iter().all(|p| (1.0..3.0).contains(&p.values[0])));
        assert_eq!(a[17], b[50 - 1 - 17]);
        assert_ne!(a[0].values, a[1].values);
        let other = spec(
            vec![Axis::parse_uniform("beam.ei_nm2=1:3").unwrap()],
            Some((50, 8)),
        );
        assert_ne!(other.point(0).values, a[0].values);
    }

    #[test]
    fn bad_keys_and_values_are_refused_by_name() {
        let e = spec(
            vec![Axis::parse_grid("beam.stiffness=1:2:2").unwrap()],
            None,
        )
        .check()
        .unwrap_err();
        assert!(format!("{e:#}").contains("beam.stiffness"), "{e:#}");
        let e = with_value(&Params::nominal(), "beam.ei_nm2", Some(-1.0)).unwrap_err();
        assert!(format!("{e:#}").contains("beam.ei_nm2"), "{e:#}");
        let e = with_value(&Params::nominal(), "beam.modes", Some(2.5)).unwrap_err();
        assert!(format!("{e:#}").contains("whole number"), "{e:#}");
        assert!(Axis::parse_grid("beam.ei_nm2=1:2").is_err());
        assert!(Axis::parse_grid("beam.ei_nm2=1:2:0").is_err());
        assert!(Axis::parse_uniform("beam.ei_nm2=2:1").is_err());
        assert!(parse_shard("3/2").is_err());
        assert_eq!(parse_shard("2/3").unwrap(), (2, 3));
        let p = with_value(&Params::nominal(), "beam.ei_nm2", Some(2.5)).unwrap();
        assert_eq!(p.beam.ei_nm2, 2.5);
        let p = with_value(&Params::nominal(), "beam.modes", Some(4.0)).unwrap();
        assert_eq!(p.beam.modes, 4);
    }

    #[test]
    fn merging_shards_restores_the_order() {
        let h = "point,x,controller\n";
        let a = format!("{h}0,1,a\n0,1,b\n2,3,a\n2,3,b\n");
        let b = format!("{h}1,2,a\n1,2,b\n");
        let m = merge(&[b, a]).unwrap();
        assert_eq!(m, format!("{h}0,1,a\n0,1,b\n1,2,a\n1,2,b\n2,3,a\n2,3,b\n"));
        assert!(merge(&["point,y\n".into(), h.into()]).is_err());
        let dup = format!("{h}0,1,a\n");
        assert!(merge(&[dup.clone(), format!("{h}1,2,a\n0,1,a\n")]).is_err());
        assert_eq!(shard_points(5, (2, 2)), vec![1, 3]);
    }
}
