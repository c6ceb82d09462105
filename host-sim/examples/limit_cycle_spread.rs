//! How far the LQG-only limit cycle moves with its start (`fip_host_sim::bench::limit_cycle`):
//! the rigid-model LQG alone on the flexible plant, encoders unquantised, from 16 tilts
//! 10 deg + k x 0.001 deg (k = 0 to 15), 10 s each; over 5-10 s, the rms tip deflection about
//! its mean and the frequency of its upward zero crossings; their mean, standard deviation,
//! standard error and range over the 16, for each integrator named (`METHOD-SUBSTEPS`, default
//! rk4-80 rk4-160 rk4-10):
//!
//! ```sh
//! cargo run --release -p fip-host-sim --example limit_cycle_spread -- rk4-80 rk4-160 rk4-10
//! ```
use fip_host_sim::bench::limit_cycle::{self, Stats};
use fip_host_sim::params::{Integrator, Method};
use fip_host_sim::Params;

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

fn line(s: &Stats) -> String {
    format!(
        "{:.2}, sd {:.2} ({:.1} %), se {:.2}, range {:.2}-{:.2}",
        s.mean,
        s.sd,
        100.0 * s.sd / s.mean,
        s.se,
        s.min,
        s.max
    )
}

fn main() -> std::process::ExitCode {
    let mut specs: Vec<String> = std::env::args().skip(1).collect();
    if specs.is_empty() {
        specs = ["rk4-80", "rk4-160", "rk4-10"].map(String::from).to_vec();
    }
    for spec in &specs {
        let integrator = match parse(spec) {
            Ok(i) => i,
            Err(e) => {
                eprintln!("limit_cycle_spread: {e}");
                return std::process::ExitCode::from(2);
            }
        };
        eprint!("{spec}: ");
        let dots = || eprint!(".");
        match limit_cycle::spread(&Params::nominal(), &integrator, 2, &dots) {
            Ok(s) => {
                eprintln!();
                println!(
                    "{spec} ({} runs): rms tip deflection (mm) {}; frequency (Hz) {}",
                    s.runs,
                    line(&s.amplitude_mm),
                    line(&s.frequency_hz)
                );
            }
            Err(e) => {
                eprintln!();
                println!("{spec}: {e}");
            }
        }
    }
    std::process::ExitCode::SUCCESS
}
