//! The firmware's defmt log: UART1's bytes decoded with the image's own table.

use anyhow::Context;
use defmt_decoder::{DecodeError, Table};
use std::path::Path;

/// One decoded log line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogLine {
    /// Level name (`INFO`, `WARN`, ...), empty for a println.
    pub level: String,
    /// The formatted message.
    pub message: String,
}

impl std::fmt::Display for LogLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}", self.level, self.message)
    }
}

/// Decodes `bytes` (rzcobs-framed defmt stream) with the table of `elf`. Malformed frames are
/// skipped and counted in the second value.
pub fn decode(elf: &Path, bytes: &[u8]) -> anyhow::Result<(Vec<LogLine>, usize)> {
    let image = std::fs::read(elf).with_context(|| format!("reading {}", elf.display()))?;
    let table = Table::parse(&image)
        .with_context(|| format!("reading the defmt table of {}", elf.display()))?
        .with_context(|| {
            format!(
                "{} has no defmt table (built without `defmt`?)",
                elf.display()
            )
        })?;
    let mut decoder = table.new_stream_decoder();
    decoder.received(bytes);
    let mut lines = Vec::new();
    let mut malformed = 0;
    loop {
        match decoder.decode() {
            Ok(frame) => lines.push(LogLine {
                level: frame
                    .level()
                    .map(|l| l.as_str().to_uppercase())
                    .unwrap_or_default(),
                message: frame.display_message().to_string(),
            }),
            Err(DecodeError::UnexpectedEof) => break,
            Err(DecodeError::Malformed) => {
                malformed += 1;
                if malformed > bytes.len() {
                    break; // no progress: never loop on a broken stream
                }
            }
        }
    }
    Ok((lines, malformed))
}
