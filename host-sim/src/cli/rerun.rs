//! `host-sim rerun DIR [--out OUT] [--check]`: repeats the run recorded in DIR/summary.json and,
//! with `--check`, compares the new run.csv with DIR/run.csv byte for byte.
//!
//! What is repeated: the recorded `command_line` (a `run`, `hil` or `pil` command) with `--out`
//! replaced; when that is absent or no longer parses, a command built from the recorded keys
//! (`controller`, `plant`, `theta0_deg`, `duration_s`, `seed`, `designed_for`, `csv_every`,
//! `link`, the HIL `mode`). The plant is the recorded one: the recorded `--params` file when it
//! still has the recorded SHA-256, else the resolved `params` of the summary written to
//! OUT/params.toml (TOML prints every f64 so that it parses back to the same bits) and passed as
//! `--params`. A differing build (`version`, `git_commit`) or design (`coefficients_sha256`) is
//! reported.

use super::{Cli, Command};
use anyhow::Context;
use clap::Parser;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit code of `rerun --check` when the new run.csv differs from the recorded one.
pub const EXIT_RERUN_DIFFERS: u8 = 4;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Directory of the run to repeat (its summary.json and run.csv).
    pub dir: PathBuf,
    /// Output directory of the repeat (default: DIR/rerun).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compare the new run.csv with DIR/run.csv byte for byte; exit 4 if they differ.
    #[arg(long)]
    pub check: bool,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let summary_path = args.dir.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("cannot read {}", summary_path.display()))?;
    let summary: Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", summary_path.display()))?;
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("rerun"));
    super::common::check_out_dir(&out)?;
    let argv = command_of(&summary, &out)?;
    println!("rerun: host-sim {}", argv.join(" "));
    let mut cli = Cli::try_parse_from(std::iter::once("host-sim".to_string()).chain(argv.clone()))
        .map_err(|e| anyhow::anyhow!("the repeated command does not parse: {e}"))?;
    // The repeat records the command it repeats (so that it can be repeated in turn), not
    // this `rerun` one.
    let scenario = match &mut cli.command {
        Command::Run(a) => &mut a.scenario_args,
        Command::Hil(a) => &mut a.scenario_args,
        Command::Pil(a) => &mut a.scenario,
        _ => anyhow::bail!(
            "{} records no run, hil or pil command",
            summary_path.display()
        ),
    };
    scenario.command_line = Some(argv);
    let code = super::dispatch(cli.command)?;
    let new_text = std::fs::read_to_string(out.join("summary.json"))
        .with_context(|| format!("the repeat wrote no {}/summary.json", out.display()))?;
    let new: Value = serde_json::from_str(&new_text)?;
    for key in ["version", "git_commit", "coefficients_sha256"] {
        if summary.get(key).is_some() && summary.get(key) != new.get(key) {
            eprintln!(
                "rerun: {key} differs: recorded {}, now {}",
                summary[key],
                new.get(key).unwrap_or(&Value::Null)
            );
        }
    }
    if !args.check {
        return Ok(code);
    }
    let a = std::fs::read(args.dir.join("run.csv"))
        .with_context(|| format!("cannot read {}/run.csv", args.dir.display()))?;
    let b = std::fs::read(out.join("run.csv"))
        .with_context(|| format!("the repeat wrote no {}/run.csv", out.display()))?;
    match first_difference(&a, &b) {
        None => {
            println!(
                "rerun --check: run.csv identical ({} bytes, {} lines)",
                a.len(),
                a.iter().filter(|&&c| c == b'\n').count()
            );
            Ok(code)
        }
        Some((line, byte)) => {
            eprintln!(
                "rerun --check: run.csv differs from {}: first at line {line} (byte {byte}); \
                 {} vs {} bytes",
                args.dir.join("run.csv").display(),
                a.len(),
                b.len()
            );
            Ok(ExitCode::from(EXIT_RERUN_DIFFERS))
        }
    }
}

/// The first byte where `a` and `b` differ (1-based line, 0-based byte), if they do.
pub fn first_difference(a: &[u8], b: &[u8]) -> Option<(usize, usize)> {
    let n = a.iter().zip(b).take_while(|(x, y)| x == y).count();
    if n == a.len() && n == b.len() {
        return None;
    }
    Some((1 + a[..n].iter().filter(|&&c| c == b'\n').count(), n))
}

/// The command that repeats the run of `summary`, writing to `out`.
fn command_of(summary: &Value, out: &Path) -> anyhow::Result<Vec<String>> {
    let recorded: Option<Vec<String>> =
        summary
            .get("command_line")
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|s| s.as_str().map(String::from))
                    .collect()
            });
    let parses = |argv: &[String]| {
        matches!(
            Cli::try_parse_from(std::iter::once("host-sim").chain(argv.iter().map(|s| s.as_str())))
                .map(|c| c.command),
            Ok(Command::Run(_) | Command::Hil(_) | Command::Pil(_))
        )
    };
    let mut argv = match recorded {
        Some(a) if parses(&a) => a,
        _ => from_keys(summary)?,
    };
    strip_option(&mut argv, "--out");
    let had_params = strip_option(&mut argv, "--params");
    if let Some(p) = params_file_for(summary, out, had_params)? {
        argv.push("--params".into());
        argv.push(p.display().to_string());
    }
    argv.push("--out".into());
    argv.push(out.display().to_string());
    Ok(argv)
}

/// Removes `--name VALUE` and `--name=VALUE` from `argv`; the last value removed, if any.
fn strip_option(argv: &mut Vec<String>, name: &str) -> Option<String> {
    let mut found = None;
    let mut i = 0;
    while i < argv.len() {
        if argv[i] == name && i + 1 < argv.len() {
            found = Some(argv.remove(i + 1));
            argv.remove(i);
        } else if let Some(v) = argv[i].strip_prefix(&format!("{name}=")) {
            found = Some(v.to_string());
            argv.remove(i);
        } else {
            i += 1;
        }
    }
    found
}

/// The parameter file of the repeat: the recorded file while it still has the recorded hash,
/// else the recorded resolved parameters written to `out/params.toml` (also when no file was
/// given but the recorded parameters are not this build's nominal ones); `None`: the nominal
/// plant, as recorded.
fn params_file_for(
    summary: &Value,
    out: &Path,
    had_params: Option<String>,
) -> anyhow::Result<Option<PathBuf>> {
    let recorded_file = summary
        .get("params_file")
        .and_then(|v| v.as_str())
        .map(PathBuf::from)
        .or(had_params.map(PathBuf::from));
    let cwd = summary
        .get("cwd")
        .and_then(|v| v.as_str())
        .map(PathBuf::from);
    let recorded_sha = summary.get("params_sha256").and_then(|v| v.as_str());
    let Some(params_value) = summary.get("params").filter(|v| v.is_object()) else {
        // An older summary without the resolved parameters: the file as recorded.
        return Ok(recorded_file);
    };
    let params: crate::Params = serde_json::from_value(params_value.clone())
        .context("the recorded params do not describe a plant")?;
    if let Some(f) = &recorded_file {
        let path = match (&cwd, f.is_relative()) {
            (Some(c), true) => c.join(f),
            _ => f.clone(),
        };
        if let (Ok((_, sha)), Some(want)) = (crate::Params::load_with_sha256(&path), recorded_sha) {
            if sha == want {
                return Ok(Some(path));
            }
        }
        eprintln!(
            "rerun: {} is gone or changed since the run (SHA-256 differs): using the recorded \
             parameters",
            path.display()
        );
    } else {
        let mut nominal = crate::Params::nominal();
        nominal.sensors.seed = params.sensors.seed;
        if nominal == params {
            return Ok(None);
        }
        eprintln!(
            "rerun: the recorded parameters are not this build's nominal ones: using the \
             recorded parameters"
        );
    }
    let path = out.join("params.toml");
    std::fs::write(&path, params.to_toml_string())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(Some(path))
}

/// A `run`/`hil`/`pil` command from the summary's keys (a summary without a command line).
fn from_keys(s: &Value) -> anyhow::Result<Vec<String>> {
    let text = |k: &str| -> anyhow::Result<String> {
        match s.get(k) {
            Some(Value::String(v)) => Ok(v.clone()),
            Some(Value::Number(n)) => Ok(n.to_string()),
            _ => anyhow::bail!("the summary has no {k:?} to repeat the run from"),
        }
    };
    let link = text("link")?;
    let mut argv = match link.as_str() {
        "in-process" => vec!["run".to_string()],
        "hil" => vec!["hil".into(), "--mode".into(), text("mode")?],
        l if l.starts_with("pil:") => vec!["pil".into(), "--board".into(), l[4..].to_string()],
        l => anyhow::bail!("cannot repeat a run over the link {l:?}"),
    };
    for (opt, key) in [
        ("--controller", "controller"),
        ("--plant", "plant"),
        ("--theta0-deg", "theta0_deg"),
        ("--duration", "duration_s"),
        ("--seed", "seed"),
        ("--design-for", "designed_for"),
        ("--csv-every", "csv_every"),
    ] {
        argv.push(opt.into());
        argv.push(text(key)?);
    }
    if let Some(f) = s.get("params_file").and_then(|v| v.as_str()) {
        argv.push("--params".into());
        argv.push(f.into());
    }
    Ok(argv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_are_stripped_in_both_spellings() {
        let mut a: Vec<String> = ["run", "--out", "x", "--params=p", "--controller", "lqg"]
            .map(String::from)
            .to_vec();
        assert_eq!(strip_option(&mut a, "--out").as_deref(), Some("x"));
        assert_eq!(strip_option(&mut a, "--params").as_deref(), Some("p"));
        assert_eq!(a, ["run", "--controller", "lqg"]);
    }

    #[test]
    fn the_first_difference_is_located() {
        assert_eq!(first_difference(b"a\nb\n", b"a\nb\n"), None);
        assert_eq!(first_difference(b"a\nb\n", b"a\nc\n"), Some((2, 2)));
        assert_eq!(first_difference(b"a\nb\n", b"a\nb\nc"), Some((3, 4)));
    }
}
