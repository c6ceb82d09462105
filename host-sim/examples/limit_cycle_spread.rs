//! How far the LQG-only limit cycle moves with its start: the rigid-model LQG alone on the
//! flexible plant, encoders unquantised, from 16 tilts 10 deg + k x 0.001 deg
//! (k = 0 to 15), 10 s each; over 5-10 s, the rms tip deflection about its mean and the
//! frequency of its upward zero crossings; their mean, standard deviation and standard error
//! over the 16, for each integrator named (`METHOD-SUBSTEPS`, default rk4-80 rk4-160 rk4-10):
//!
//! ```sh
//! cargo run --release -p fip-host-sim --example limit_cycle_spread -- rk4-80 rk4-160 rk4-10
//! ```
use fip_host_sim::params::{Integrator, Method};
use fip_host_sim::plant::PlantKind;
use fip_host_sim::report::csv::Row;
use fip_host_sim::sim::closed_loop::{self, Scenario};
use fip_host_sim::Params;
use fip_shared::ControllerMode;

/// Over the rows from `from_s` on: the rms tip deflection about its mean (m) and the frequency
/// of its upward crossings of that mean (Hz).
fn limit_cycle(rows: &[Row], from_s: f64) -> (f64, f64) {
    let tail: Vec<&Row> = rows.iter().filter(|r| r.t_s >= from_s).collect();
    let n = tail.len() as f64;
    let mean = tail.iter().map(|r| r.tip_w_m).sum::<f64>() / n;
    let rms = (tail.iter().map(|r| (r.tip_w_m - mean).powi(2)).sum::<f64>() / n).sqrt();
    let ups: Vec<f64> = tail
        .windows(2)
        .filter_map(|w| {
            let (a, b) = (w[0].tip_w_m - mean, w[1].tip_w_m - mean);
            (a < 0.0 && b >= 0.0).then(|| w[0].t_s + (w[1].t_s - w[0].t_s) * (-a) / (b - a))
        })
        .collect();
    let hz = match (ups.first(), ups.last()) {
        (Some(f), Some(l)) if l > f => (ups.len() - 1) as f64 / (l - f),
        _ => 0.0,
    };
    (rms, hz)
}

/// Mean, standard deviation (n - 1) and standard error.
fn stats(v: &[f64]) -> (f64, f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (m, sd, sd / n.sqrt())
}

/// `METHOD-SUBSTEPS` (`rk4-80`), or why not.
fn parse(spec: &str) -> Result<Integrator, String> {
    let bad = || format!("{spec}: expected METHOD-SUBSTEPS, METHOD one of rk4 dp5 etd2 etd4");
    let (m, s) = spec.split_once('-').ok_or_else(bad)?;
    let method = match m {
        "rk4" => Method::Rk4,
        "dp5" => Method::Dp5,
        "etd2" => Method::Etd2,
        "etd4" => Method::Etd4,
        _ => return Err(bad()),
    };
    let substeps_per_period = s.parse().map_err(|_| bad())?;
    Ok(Integrator {
        method,
        substeps_per_period,
    })
}

fn main() {
    let mut specs: Vec<String> = std::env::args().skip(1).collect();
    if specs.is_empty() {
        specs = ["rk4-80", "rk4-160", "rk4-10"].map(String::from).to_vec();
    }
    for spec in &specs {
        let mut p = Params::nominal();
        p.sensors.quantize = false;
        p.integrator = match parse(spec) {
            Ok(i) => i,
            Err(e) => {
                eprintln!("limit_cycle_spread: {e}");
                std::process::exit(2);
            }
        };
        let (mut amp_mm, mut hz) = (Vec::new(), Vec::new());
        for k in 0..16 {
            let deg = 10.0 + f64::from(k) * 0.001;
            eprint!("\r{spec}: tilt {deg:.3} deg ({}/16)", k + 1);
            let scn = Scenario {
                mode: ControllerMode::Lqg,
                plant: PlantKind::Flexible,
                params: p.clone(),
                theta0_rad: deg.to_radians(),
                duration_s: 10.0,
                stop_on_divergence: false,
                events: Default::default(),
            };
            let mut link = scn.in_process_link();
            let run = match closed_loop::run(&scn, &mut link) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("\n{spec} from {deg} deg: {e}; left out");
                    continue;
                }
            };
            match limit_cycle(&run.rows, 5.0) {
                (a, f) if a.is_finite() && f > 0.0 => {
                    amp_mm.push(a * 1e3);
                    hz.push(f);
                }
                _ => eprintln!("\n{spec} from {deg} deg: no limit cycle over 5-10 s; left out"),
            }
        }
        if amp_mm.len() < 2 {
            println!("{spec}: fewer than 2 runs with a limit cycle");
            continue;
        }
        eprintln!();
        let (am, asd, ase) = stats(&amp_mm);
        let (fm, fsd, fse) = stats(&hz);
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            (lo, v.iter().copied().fold(lo, f64::max))
        };
        let ((alo, ahi), (flo, fhi)) = (range(&amp_mm), range(&hz));
        println!(
            "{spec} ({} runs): rms tip deflection {am:.2} mm, sd {asd:.2} ({:.1} %), se {ase:.2}, \
             range {alo:.2}-{ahi:.2}; frequency {fm:.2} Hz, sd {fsd:.2} ({:.1} %), se {fse:.2}, \
             range {flo:.2}-{fhi:.2}",
            amp_mm.len(),
            100.0 * asd / am,
            100.0 * fsd / fm
        );
    }
}
