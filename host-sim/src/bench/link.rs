//! Benchmark figures of the link (to be written).

/// Adds this part's figures to `out`.
pub fn collect(
    _quick: bool,
    _out: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    Ok(())
}
