//! The target images within their budgets (tests/budgets/target.toml): instructions per step of
//! the paper's runs within +3 %, flash, static RAM and stack within +5 % of the recorded figures;
//! docs/budgets.md is the table generated from that file. A deliberate change:
//! `cargo run -p fip-tests --bin budgets -- update --reason "..."`, committed with both files.

use fip_tests::budgets::{self, Budgets, BUDGET_FILE, DOCS_FILE};

#[test]
fn every_figure_is_within_its_budget() {
    let b = Budgets::load();
    let rows = b.check(&budgets::measure());
    let table = budgets::report(&rows);
    println!("{table}");
    assert!(
        rows.iter().all(|r| r.2),
        "figures above their budgets in {BUDGET_FILE} (a deliberate change: \
         `cargo run -p fip-tests --bin budgets -- update --reason ...`):\n{table}"
    );
}

#[test]
fn the_docs_table_is_the_one_generated_from_the_budget_file() {
    let b = Budgets::load();
    // The file is what `update` writes (no figure added or edited by hand out of its format).
    let text = std::fs::read_to_string(budgets::root().join(BUDGET_FILE)).unwrap();
    assert_eq!(
        text,
        b.to_toml(),
        "{BUDGET_FILE} is not in the generated form"
    );
    let docs = std::fs::read_to_string(budgets::root().join(DOCS_FILE)).unwrap_or_default();
    assert!(
        docs == b.to_markdown(),
        "{DOCS_FILE} differs from the table of {BUDGET_FILE}: \
         `cargo run -p fip-tests --bin budgets -- docs`"
    );
}

/// The check itself: a figure 3.1 % over an instruction budget fails, 2.9 % passes; 5.1 % over a
/// memory budget fails; a figure more than 10 % below its budget fails (stale); a figure the
/// file lacks fails, and so does one it has that is missing.
#[test]
fn the_margins_are_the_stated_ones() {
    let b = Budgets::parse(
        "measured = \"x\"\nreason = \"y\"\n[mps2-an386]\ninstructions_coordinated_max = 1000\n\
         flash_pil_bytes = 1000\n[stm32f405]\nstack_peak_bytes = 100\n",
    )
    .unwrap();
    let fig = |board: &str, name: &str, value: f64| budgets::Figure {
        board: board.into(),
        name: name.into(),
        value,
    };
    let ok = |figs: Vec<budgets::Figure>| b.check(&figs).iter().all(|r| r.2);
    let all = |i: f64, f: f64, s: f64| {
        vec![
            fig("mps2-an386", "instructions_coordinated_max", i),
            fig("mps2-an386", "flash_pil_bytes", f),
            fig("stm32f405", "stack_peak_bytes", s),
        ]
    };
    assert!(ok(all(1029.0, 1049.0, 104.9)));
    assert!(!ok(all(1031.0, 1000.0, 100.0)));
    assert!(!ok(all(1000.0, 1051.0, 100.0)));
    assert!(!ok(all(1000.0, 1000.0, 105.1)));
    assert!(ok(all(901.0, 901.0, 90.1)));
    assert!(!ok(all(899.0, 1000.0, 100.0)));
    assert!(!ok(all(1000.0, 899.0, 100.0)));
    assert!(!ok(all(1000.0, 1000.0, 89.9)));
    let mut extra = all(1000.0, 1000.0, 100.0);
    extra.push(fig("stm32f405", "flash_pil_bytes", 1.0));
    assert!(!ok(extra));
    assert!(!ok(all(1000.0, 1000.0, 100.0)[..2].to_vec()));
}
