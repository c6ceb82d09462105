//! The target images' budgets (tests/budgets/target.toml, docs/budgets.md):
//!
//! - `budgets check`: measures every figure and compares it with its budget (exit 1 on excess);
//! - `budgets update --reason TEXT`: measures, prints the old and new figures, and rewrites the
//!   budget file and docs/budgets.md (commit both, with the reason);
//! - `budgets docs`: rewrites the file in its generated form and docs/budgets.md from it, the
//!   figures as they stand (after a hand edit of `measured` or `reason`).
//!
//! Run as `cargo run -p fip-tests --bin budgets -- COMMAND`.

use fip_tests::budgets::{self, Budgets, BUDGET_FILE, DOCS_FILE};
use std::process::ExitCode;

fn git(args: &[&str]) -> String {
    std::process::Command::new("git")
        .args(args)
        .current_dir(budgets::root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn rustc_version() -> String {
    std::process::Command::new("/usr/bin/rustc")
        .arg("--version")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "rustc unknown".into())
}

fn write(path: &str, text: &str) {
    let p = budgets::root().join(path);
    std::fs::write(&p, text).unwrap_or_else(|e| panic!("writing {}: {e}", p.display()));
    println!("wrote {}", p.display());
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("check") => {
            let b = Budgets::load();
            let rows = b.check(&budgets::measure());
            print!("{}", budgets::report(&rows));
            if rows.iter().all(|r| r.2) {
                println!("every figure within its budget ({BUDGET_FILE})");
                ExitCode::SUCCESS
            } else {
                eprintln!("error: figures above their budgets ({BUDGET_FILE}); a deliberate change: `budgets update --reason ...`");
                ExitCode::FAILURE
            }
        }
        Some("update") => {
            let reason = match (args.get(1).map(String::as_str), args.get(2)) {
                (Some("--reason"), Some(r)) if !r.trim().is_empty() => r.clone(),
                _ => {
                    eprintln!("error: `budgets update --reason TEXT`: say why the figures change");
                    return ExitCode::from(2);
                }
            };
            let old = std::fs::read_to_string(budgets::root().join(BUDGET_FILE))
                .ok()
                .and_then(|t| Budgets::parse(&t).ok());
            let measured = budgets::measure();
            if let Some(old) = &old {
                println!("old -> new ({BUDGET_FILE}):");
                print!("{}", budgets::report(&old.check(&measured)));
            }
            let date = std::process::Command::new("date")
                .args(["-u", "+%F"])
                .output()
                .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
                .unwrap_or_default();
            let dirty = if git(&["status", "--porcelain", "--untracked-files=no"]).is_empty() {
                ""
            } else {
                " with uncommitted changes"
            };
            let new = Budgets {
                measured: format!(
                    "on {date} at {}{dirty} ({}; QEMU {})",
                    git(&["rev-parse", "--short", "HEAD"]),
                    rustc_version(),
                    qemu_version()
                ),
                reason,
                figures: measured,
            };
            write(BUDGET_FILE, &new.to_toml());
            write(DOCS_FILE, &new.to_markdown());
            println!("commit both files with the reason");
            ExitCode::SUCCESS
        }
        Some("docs") => {
            let b = Budgets::load();
            write(BUDGET_FILE, &b.to_toml());
            write(DOCS_FILE, &b.to_markdown());
            ExitCode::SUCCESS
        }
        _ => {
            eprintln!("usage: budgets check | update --reason TEXT | docs");
            ExitCode::from(2)
        }
    }
}

fn qemu_version() -> String {
    std::process::Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .ok()
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout)
                .split_whitespace()
                .nth(3)
                .map(String::from)
        })
        .unwrap_or_else(|| "unknown".into())
}
