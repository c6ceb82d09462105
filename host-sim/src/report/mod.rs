//! Run records, CSV and JSON output, plots.

pub mod csv;
pub mod paper;
pub mod plots;
