//! Run records, CSV and JSON output, plots.

pub mod csv;
