//! OpenSim storage files (`.sto`, `.mot`).
//!
//! Three header generations occur in the wild, all ending in a line `endheader`:
//! - version 1 (OpenSim 3–4): a name line, then `key=value` lines such as `version=1`,
//!   `nRows=6097`, `nColumns=24`, `inDegrees=yes`, and free prose;
//! - the older SIMM `.mot` header: a name line, then `datacolumns 19`, `datarows 6097`,
//!   `range 0 60.96` (space separated);
//! - OpenSim 4 `version=2+` headers with `OpenSimVersion=…`, `DataType=double`.
//!
//! After `endheader` comes one line of column labels (the first is `time`) and the rows. Fields are
//! tab separated when the label line has a tab, else whitespace separated; padding spaces and a
//! trailing delimiter are tolerated.

use super::{number, numbered_lines, TextError};

/// A parsed OpenSim storage file (`.sto`, `.mot`): header keys and labelled columns.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Storage {
    /// The first header line (e.g. `Coordinates`).
    pub name: String,
    /// The `version=` header value, when present.
    pub version: Option<u32>,
    /// `inDegrees=yes|no`; `None` when the header does not say.
    pub in_degrees: Option<bool>,
    /// `nRows` / `datarows` as declared.
    pub declared_rows: Option<usize>,
    /// Column labels; `labels[0]` is `time`.
    pub labels: Vec<String>,
    /// Column-major values: `columns[c][row]`.
    pub columns: Vec<Vec<f64>>,
    /// The file line of each row (1-based), for located errors downstream.
    pub row_lines: Vec<usize>,
    /// Problems that did not stop the parse (a truncated last row, a row count off the header's).
    pub warnings: Vec<String>,
}

impl Storage {
    /// The column labelled `label`.
    pub fn column(&self, label: &str) -> Option<&[f64]> {
        self.labels
            .iter()
            .position(|l| l == label)
            .map(|i| self.columns[i].as_slice())
    }

    /// The `time` column [s].
    pub fn time_s(&self) -> &[f64] {
        &self.columns[0]
    }

    /// Data rows.
    pub fn rows(&self) -> usize {
        self.row_lines.len()
    }
}

fn parse_flag(value: &str) -> Option<bool> {
    match value.trim().to_ascii_lowercase().as_str() {
        "yes" | "true" | "1" => Some(true),
        "no" | "false" | "0" => Some(false),
        _ => None,
    }
}

fn split_fields(line: &str, tabbed: bool) -> Vec<&str> {
    let mut fields: Vec<&str> = if tabbed {
        line.split('\t').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    };
    while fields.last().is_some_and(|f| f.is_empty()) {
        fields.pop();
    }
    fields
}

/// Parses the text of a `.sto` or `.mot` file.
pub fn parse_storage(text: &str) -> Result<Storage, TextError> {
    if text.trim().is_empty() {
        return Err(TextError::at(1, "empty file"));
    }
    let mut lines = numbered_lines(text).peekable();
    let mut storage = Storage::default();
    let mut declared_columns = None;
    let mut saw_end = false;
    let mut last_line = 1;
    if let Some((_, first)) = lines.peek() {
        if !first.contains('=') && !first.trim().eq_ignore_ascii_case("endheader") {
            storage.name = first.trim().to_string();
            lines.next();
        }
    }
    for (n, line) in lines.by_ref() {
        last_line = n;
        let line = line.trim();
        if line.eq_ignore_ascii_case("endheader") {
            saw_end = true;
            break;
        }
        let (key, value) = match line.split_once('=') {
            Some((k, v)) => (k.trim(), v.trim()),
            // SIMM headers: `datarows 6097`.
            None => match line.split_once(char::is_whitespace) {
                Some((k, v)) => (k.trim(), v.trim()),
                None => continue,
            },
        };
        let count = |v: &str| -> Result<usize, TextError> {
            v.parse::<usize>()
                .map_err(|_| TextError::at(n, format!("{key}={v:?} is not a row or column count")))
        };
        match key {
            "nRows" | "datarows" => storage.declared_rows = Some(count(value)?),
            "nColumns" | "datacolumns" => declared_columns = Some(count(value)?),
            "inDegrees" => {
                storage.in_degrees = Some(parse_flag(value).ok_or_else(|| {
                    TextError::at(n, format!("inDegrees={value:?} is neither yes nor no"))
                })?)
            }
            "version" => storage.version = value.parse().ok(),
            _ => {}
        }
    }
    if !saw_end {
        return Err(TextError::at(
            last_line,
            "no `endheader` line: not an OpenSim storage file, or its header is cut off",
        ));
    }
    let (label_line, labels) = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some((n, l)) => break (n, l),
            None => {
                return Err(TextError::at(
                    last_line + 1,
                    "the file ends after `endheader`: no column labels",
                ))
            }
        }
    };
    let tabbed = labels.contains('\t');
    storage.labels = split_fields(labels, tabbed)
        .into_iter()
        .map(str::to_string)
        .collect();
    if !storage
        .labels
        .first()
        .is_some_and(|l| l.eq_ignore_ascii_case("time"))
    {
        return Err(TextError::at(
            label_line,
            format!(
                "the first column is {:?}, OpenSim storage needs `time`",
                storage.labels.first().map(String::as_str).unwrap_or("")
            ),
        ));
    }
    for (i, label) in storage.labels.iter().enumerate() {
        if storage.labels[..i].contains(label) {
            return Err(TextError::in_column(
                label_line,
                label,
                "label appears twice",
            ));
        }
    }
    if let Some(c) = declared_columns {
        if c != storage.labels.len() {
            return Err(TextError::at(
                label_line,
                format!(
                    "the header declares {c} columns, the label line names {}",
                    storage.labels.len()
                ),
            ));
        }
    }
    let width = storage.labels.len();
    storage.columns = vec![Vec::new(); width];
    let ends_with_newline = text.ends_with('\n');
    let body: Vec<(usize, &str)> = lines.filter(|(_, l)| !l.trim().is_empty()).collect();
    for (k, &(n, line)) in body.iter().enumerate() {
        let fields = split_fields(line, tabbed);
        if fields.len() != width {
            if k + 1 == body.len() && !ends_with_newline && fields.len() < width {
                storage.warnings.push(format!(
                    "line {n}: the last row is cut off ({} of {width} fields) and was dropped",
                    fields.len()
                ));
                break;
            }
            return Err(TextError::at(
                n,
                format!(
                    "{} fields, the label line names {width} columns",
                    fields.len()
                ),
            ));
        }
        for (c, field) in fields.iter().enumerate() {
            let value = number(field).ok_or_else(|| {
                TextError::in_column(n, &storage.labels[c], format!("{field:?} is not a number"))
            })?;
            storage.columns[c].push(value);
        }
        storage.row_lines.push(n);
    }
    if storage.row_lines.is_empty() {
        return Err(TextError::at(
            label_line + 1,
            "no data rows after the labels",
        ));
    }
    if let Some(declared) = storage.declared_rows {
        if declared != storage.rows() {
            storage.warnings.push(format!(
                "the header declares {declared} rows, the file holds {}{}",
                storage.rows(),
                if declared > storage.rows() {
                    " (truncated?)"
                } else {
                    ""
                }
            ));
        }
    }
    Ok(storage)
}

#[cfg(test)]
mod tests {
    use super::*;

    const VERSION_1: &str = "Coordinates\nversion=1\nnRows=3\nnColumns=3\ninDegrees=yes\n\nUnits are S.I. units\n\nendheader\ntime\tknee_angle_r\thip_flexion_r\n      0.00000000\t     -9.03\t1.5\n      0.01000000\t     -9.23\t1.6\n0.02\t-9.5\t1.7\n";

    #[test]
    fn version_1_header_and_padded_tab_rows() {
        let s = parse_storage(VERSION_1).unwrap();
        assert_eq!(s.name, "Coordinates");
        assert_eq!(s.version, Some(1));
        assert_eq!(s.in_degrees, Some(true));
        assert_eq!(s.labels, ["time", "knee_angle_r", "hip_flexion_r"]);
        assert_eq!(s.column("knee_angle_r").unwrap(), [-9.03, -9.23, -9.5]);
        assert_eq!(s.time_s(), [0.0, 0.01, 0.02]);
        assert_eq!(s.row_lines, [11, 12, 13]);
        assert!(s.warnings.is_empty());
    }

    #[test]
    fn trailing_tabs_crlf_and_no_in_degrees() {
        let text = "Normalized EMG Linear Envelopes\r\nnRows=2\r\nnColumns=3\r\n\r\nendheader\r\ntime\t  a\t b\t\r\n0\t 0.1\t 0.2\t\r\n0.01\t 0.3\t 0.4\t\r\n";
        let s = parse_storage(text).unwrap();
        assert_eq!(s.labels, ["time", "a", "b"]);
        assert_eq!(s.column("b").unwrap(), [0.2, 0.4]);
        assert_eq!(s.in_degrees, None);
    }

    #[test]
    fn simm_header_with_space_separated_fields() {
        let text = "walk.mot\ndatacolumns 2\ndatarows 2\nrange 0 0.01\nendheader\ntime knee\n0 1.0\n0.01 2.0\n";
        let s = parse_storage(text).unwrap();
        assert_eq!(s.declared_rows, Some(2));
        assert_eq!(s.column("knee").unwrap(), [1.0, 2.0]);
    }

    #[test]
    fn a_cut_off_last_row_is_dropped_with_a_warning() {
        let text = "x\nnRows=3\nendheader\ntime\ta\tb\n0\t1\t2\n0.01\t3\t4\n0.02\t5";
        let s = parse_storage(text).unwrap();
        assert_eq!(s.rows(), 2);
        assert!(
            s.warnings[0].contains("line 7: the last row is cut off"),
            "{:?}",
            s.warnings
        );
        assert!(s.warnings[1].contains("declares 3 rows, the file holds 2 (truncated?)"));
    }

    #[test]
    fn errors_are_located() {
        // Located at the end of the file, where `endheader` was still missing.
        let e = parse_storage("x\nnRows=1\n").unwrap_err();
        assert_eq!(e.line, 3);
        assert!(e.message.contains("endheader"));
        let e = parse_storage("x\nendheader\ntime\ta\n0\t1\n0.01\tone\n").unwrap_err();
        assert_eq!((e.line, e.column.as_deref()), (5, Some("a")));
        let e = parse_storage("x\nendheader\ntime\ta\n0\t1\t2\n0.01\t1\n").unwrap_err();
        assert_eq!(e.line, 4);
        let e = parse_storage("x\nendheader\nframe\ta\n0\t1\n").unwrap_err();
        assert!(e.message.contains("needs `time`"));
        let e = parse_storage("x\nnColumns=3\nendheader\ntime\ta\n0\t1\n").unwrap_err();
        assert!(e.message.contains("declares 3 columns"));
        let e = parse_storage("x\nendheader\ntime\ta\ta\n0\t1\t1\n").unwrap_err();
        assert_eq!(e.column.as_deref(), Some("a"));
        assert_eq!(parse_storage("").unwrap_err().message, "empty file");
        let e = parse_storage("x\nendheader\ntime\ta\n").unwrap_err();
        assert!(e.message.contains("no data rows"));
    }

    #[test]
    fn nan_and_infinity_parse_for_later_judgement() {
        let s = parse_storage("x\nendheader\ntime\ta\n0\tNaN\n0.01\t-inf\n").unwrap();
        let a = s.column("a").unwrap();
        assert!(a[0].is_nan() && a[1] == f64::NEG_INFINITY);
    }
}
