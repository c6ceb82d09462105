//! `host-sim paper`: the main job. Runs the paper's cases, prints the table, writes every run's
//! CSV, one summary.json and the figures.

use crate::hil::{HilLink, LinkOptions, DEFAULT_IOX_PREFIX, DEFAULT_WAKE};
use crate::params::Params;
use crate::report::paper as report;
use crate::sim::closed_loop::{RunResult, Scenario};
use crate::sim::link::ControllerLink;
use crate::sim::paper::{self, Case};
use clap::ValueEnum;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// How the controller is reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LinkArg {
    /// The controller in its own process over iceoryx2, in lockstep (the default).
    Hil,
    /// A direct call in this process.
    InProcess,
}

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "out/paper")]
    pub out: PathBuf,
    /// Parameter file overriding the nominal plant.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// How the controller is reached.
    #[arg(long, value_enum, default_value_t = LinkArg::Hil)]
    pub link: LinkArg,
    /// Initial tilt of the paper's cases (deg).
    #[arg(long = "theta0-deg", default_value_t = 10.0)]
    pub theta0_deg: f64,
    /// Length of each run (s).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Skip the robustness sweep and the sensitivity studies.
    #[arg(long)]
    pub no_sweep: bool,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let params = Params::load_or_nominal(args.params.as_deref())?;
    let mut make_link = link_factory(args.link)?;
    let started = Instant::now();

    let mut cases = paper::paper_cases(&params, args.theta0_deg, args.duration);
    cases.extend(paper::limited_cases(
        &params,
        args.theta0_deg,
        args.duration,
    ));
    let sweep = if args.no_sweep {
        vec![]
    } else {
        paper::sweep_variants(&params)
    };
    let total = cases.len() + sweep.len() * report::SWEEP_MODES.len();

    let mut done = 0usize;
    let mut results: Vec<(Case, RunResult)> = Vec::new();
    for case in cases {
        done += 1;
        results.push(run_one(case, &mut *make_link, done, total)?);
    }
    let mut sweep_results = Vec::new();
    for v in &sweep {
        let mut row = Vec::new();
        for mode in report::SWEEP_MODES {
            let scn = Scenario {
                mode,
                plant: crate::plant::PlantKind::Flexible,
                params: v.params.clone(),
                theta0_rad: v.theta0_deg.to_radians(),
                duration_s: args.duration,
                stop_on_divergence: true,
                events: Default::default(),
            };
            let case = Case {
                name: format!("{}/{}", v.name, mode.name()),
                scenario: scn,
                linear: false,
            };
            done += 1;
            row.push(run_one(case, &mut *make_link, done, total)?);
        }
        sweep_results.push((v.clone(), row));
    }

    let study = report::Study::build(&params, &results, &sweep_results, !args.no_sweep)?;
    study.write(&args.out, &results)?;
    println!("{}", study.table());
    eprintln!(
        "paper: {} runs in {:.1} s; wrote {}",
        total,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_one(
    case: Case,
    make_link: &mut dyn FnMut(&Scenario) -> anyhow::Result<Box<dyn ControllerLink>>,
    done: usize,
    total: usize,
) -> anyhow::Result<(Case, RunResult)> {
    let t0 = Instant::now();
    eprint!("[{done:>2}/{total}] {:<34}", case.name);
    let result = paper::run_case(&case, make_link)?;
    if let Some(e) = &result.link_error {
        anyhow::bail!("{}: the link failed {e}", case.name);
    }
    eprintln!(
        " {:>6.2} s  {}",
        t0.elapsed().as_secs_f64(),
        result.one_line()
    );
    Ok((case, result))
}

type LinkFactory = Box<dyn FnMut(&Scenario) -> anyhow::Result<Box<dyn ControllerLink>>>;

fn link_factory(link: LinkArg) -> anyhow::Result<LinkFactory> {
    match link {
        LinkArg::InProcess => Ok(Box::new(|scn: &Scenario| {
            Ok(Box::new(scn.in_process_link()) as Box<dyn ControllerLink>)
        })),
        LinkArg::Hil => {
            let service = format!("fip/paper/{}", std::process::id());
            Ok(Box::new(move |scn: &Scenario| {
                let mut opts = LinkOptions::lockstep(&service, DEFAULT_IOX_PREFIX, DEFAULT_WAKE);
                opts.expected_samples = scn.periods() as usize + 1;
                let link = HilLink::start(&scn.controller_spec(), opts)?;
                Ok(Box::new(link) as Box<dyn ControllerLink>)
            }))
        }
    }
}
