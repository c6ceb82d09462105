//! `host-sim design [--params FILE] [--json] [--emit PATH]`: designs the controller from the
//! plant parameters, prints the matrices and writes the firmware's coefficients module.

use crate::design::{codegen, Design, DesignConfig};
use crate::Params;
use anyhow::Context;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Plant parameter overrides (TOML); the nominal plant without it.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Print the design as JSON (matrices as arrays of rows).
    #[arg(long)]
    pub json: bool,
    /// Write the generated Rust module (firmware/src/coefficients.rs) to PATH.
    #[arg(long, value_name = "PATH")]
    pub emit: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let params = Params::load_or_nominal(args.params.as_deref())?;
    let design = Design::new(&params, &DesignConfig::default()).context("design failed")?;
    if let Some(path) = &args.emit {
        std::fs::write(path, codegen::emit(&design))
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("design: wrote {}", path.display());
    }
    if args.json {
        let mut json = design.to_json();
        // The f32 coefficients the firmware runs, for controllers outside this workspace.
        json["firmware_coefficients"] = codegen::coefficients_json(&codegen::coefficients(&design));
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else if args.emit.is_none() {
        println!("K = {:.6}", design.k);
        println!("L = {:.6}", design.l);
        println!("(use --json for every matrix, --emit PATH for the firmware module)");
    }
    Ok(ExitCode::SUCCESS)
}
