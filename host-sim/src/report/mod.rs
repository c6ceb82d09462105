//! Outputs: [`csv`] the run record (run.csv, a row per period: part of the loop's layer), and
//! the studies' [`paper`] report and [`plots`] (their layer, see docs/architecture.md).

pub mod csv;
pub mod paper;
pub mod plots;
