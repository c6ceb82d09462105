//! `host-sim plant-info [--params FILE] [--plant flexible|rigid] --json`: the parameters as read,
//! the clamped and free modal frequencies, the RK4 sub-step count and the linearisation about
//! upright.

use super::common::PlantArg;
use crate::plant::{linear, Model, Plant, PlantKind};
use crate::Params;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file overriding the nominal plant.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Plant model.
    #[arg(long, value_enum, default_value_t = PlantArg::Flexible)]
    pub plant: PlantArg,
    /// Print JSON (the only format).
    #[arg(long)]
    pub json: bool,
}

/// The plant-info JSON object for `params` and `kind`.
pub fn info(params: &Params, kind: PlantKind) -> anyhow::Result<Value> {
    let model = Model::of_kind(params, kind)?;
    let lin = linear::linearize(&model)?;
    let plant = Plant::new(params, kind)?;
    let rows = |m: &nalgebra::DMatrix<f64>| -> Value {
        Value::Array(
            (0..m.nrows())
                .map(|i| json!((0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<f64>>()))
                .collect(),
        )
    };
    let mut out = match serde_json::to_value(params)? {
        Value::Object(map) => map,
        _ => anyhow::bail!("parameters did not serialise to an object"),
    };
    out.insert(
        "plant".into(),
        json!(match kind {
            PlantKind::Flexible => "flexible",
            PlantKind::Rigid => "rigid",
        }),
    );
    out.insert(
        "clamped_modes_hz".into(),
        json!(linear::clamped_modes_hz(&model)?),
    );
    out.insert(
        "free_modes_hz".into(),
        json!(linear::free_modes_hz(&model)?),
    );
    out.insert("substeps_per_period".into(), json!(plant.substeps()));
    out.insert("fastest_pole_rad_s".into(), json!(lin.fastest_pole_rad_s()));
    out.insert(
        "linear".into(),
        json!({
            "states": lin.state_names,
            "inputs": lin.input_names,
            "outputs": lin.output_names,
            "A": rows(&lin.a),
            "B": rows(&lin.b),
            "C": rows(&lin.c),
            "D": rows(&lin.d),
        }),
    );
    Ok(Value::Object(out))
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let params = Params::load_or_nominal(args.params.as_deref())?;
    let value = info(&params, args.plant.into())?;
    if !args.json {
        eprintln!("plant-info: printing JSON (the only format; --json is implied)");
    }
    println!("{}", serde_json::to_string_pretty(&value)?);
    Ok(ExitCode::SUCCESS)
}
