//! Parsers for the text formats labs hand over: OpenSim storage (`.sto`, `.mot`) and delimited
//! text (CSV/TSV). Both are pure functions of the file's text, so the fuzz targets and the
//! malformed-input corpus exercise exactly what ingest runs.
//!
//! Written by hand: the OpenSim storage header (key=value lines up to `endheader`, or the older
//! `datarows`/`datacolumns` keys) is not CSV, and the delimited files of EMG loggers mix header
//! prose, short rows and empty trailing fields in ways a CSV crate would reject or hide.

pub mod delimited;
pub mod storage;

/// A parse error located by 1-based line number (and column label when known).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}{}: {message}", column.as_ref().map(|c| format!(", column {c}")).unwrap_or_default())]
pub struct TextError {
    /// The line (1-based).
    pub line: usize,
    /// The column, where the error is in one.
    pub column: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl TextError {
    pub(crate) fn at(line: usize, message: impl Into<String>) -> Self {
        Self {
            line,
            column: None,
            message: message.into(),
        }
    }

    pub(crate) fn in_column(line: usize, column: &str, message: impl Into<String>) -> Self {
        Self {
            line,
            column: Some(column.to_string()),
            message: message.into(),
        }
    }
}

/// Lines without their terminator (LF or CR LF), numbered from 1.
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

/// Parses one numeric field. Rust's parser takes `NaN`, `inf` and `infinity` in any case, which is
/// what MATLAB and numpy write; finiteness is judged later, with the field's time in hand.
pub(crate) fn number(field: &str) -> Option<f64> {
    field.trim().parse::<f64>().ok()
}
