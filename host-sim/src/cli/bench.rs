//! `host-sim bench --json`: every benchmark's figures in one JSON object.

use std::process::ExitCode;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print JSON (the only format for now).
    #[arg(long)]
    pub json: bool,
    /// Fewer iterations (a smoke run; the figures are noisier).
    #[arg(long)]
    pub quick: bool,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut figures = serde_json::Map::new();
    let parts: [(&str, crate::bench::Part); 3] = [
        ("plant", crate::bench::plant::collect),
        ("controller", crate::bench::controller::collect),
        ("link", crate::bench::link::collect),
    ];
    for (name, part) in parts {
        eprintln!("bench: {name} ...");
        part(args.quick, &mut figures)?;
    }
    let json = serde_json::Value::Object(figures);
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}
