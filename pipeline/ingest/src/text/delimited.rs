//! Delimited text (CSV, TSV, whitespace): a number of header lines to skip, column names from a
//! label row or from the manifest, CR LF or LF, empty fields (an absent sample, e.g. the EMG
//! fields of the UCI files' last rows, where only the knee angle runs on).

pub use emgpipe_io::manifest::BadFieldPolicy;

use super::{number, numbered_lines, TextError};

/// How [`parse_delimited`] reads a file.
#[derive(Debug, Clone, PartialEq)]
pub struct DelimitedOptions<'a> {
    /// The field separator; `None` splits on runs of whitespace.
    pub delimiter: Option<char>,
    /// Lines before the label row (or before the data when `columns` is given).
    pub header_lines: usize,
    /// Column names when the file has no label row.
    pub columns: Option<&'a [String]>,
    /// What a field that is not a number becomes.
    pub bad_fields: BadFieldPolicy,
}

/// A parsed delimited file: labelled numeric columns.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Delimited {
    /// The skipped header lines, for format-specific checks (declared units, counts).
    pub header: Vec<String>,
    /// The column labels, in file order.
    pub labels: Vec<String>,
    /// `columns[c][row]`; `None` for an empty (or, by policy, undecodable) field.
    pub columns: Vec<Vec<Option<f64>>>,
    /// The file line (1-based) of each data row.
    pub row_lines: Vec<usize>,
    /// Fields that became missing values, each with its line and column.
    pub warnings: Vec<String>,
}

impl Delimited {
    /// The column labelled `label`.
    pub fn column(&self, label: &str) -> Option<&[Option<f64>]> {
        self.labels
            .iter()
            .position(|l| l == label)
            .map(|i| self.columns[i].as_slice())
    }
}

fn split(line: &str, delimiter: Option<char>) -> Vec<&str> {
    match delimiter {
        Some(d) => line.split(d).map(str::trim).collect(),
        None => line.split_whitespace().collect(),
    }
}

/// Parses delimited text.
pub fn parse_delimited(text: &str, options: &DelimitedOptions) -> Result<Delimited, TextError> {
    if text.trim().is_empty() {
        return Err(TextError::at(1, "empty file"));
    }
    let mut lines = numbered_lines(text);
    let mut out = Delimited::default();
    for _ in 0..options.header_lines {
        match lines.next() {
            Some((_, l)) => out.header.push(l.to_string()),
            None => {
                return Err(TextError::at(
                    out.header.len() + 1,
                    format!(
                        "the file ends inside its {}-line header",
                        options.header_lines
                    ),
                ))
            }
        }
    }
    out.labels = match options.columns {
        Some(names) => names.to_vec(),
        None => {
            let (_, labels) = lines
                .by_ref()
                .find(|(_, l)| !l.trim().is_empty())
                .ok_or_else(|| TextError::at(options.header_lines + 1, "no label row"))?;
            split(labels, options.delimiter)
                .into_iter()
                .map(str::to_string)
                .collect()
        }
    };
    let width = out.labels.len();
    if width == 0 {
        return Err(TextError::at(options.header_lines + 1, "no columns"));
    }
    out.columns = vec![Vec::new(); width];
    let mut bad = 0usize;
    for (n, line) in lines {
        if line.trim().is_empty() && options.delimiter.is_none_or(|d| !line.contains(d)) {
            continue;
        }
        let fields = split(line, options.delimiter);
        if let Some(extra) = fields.iter().skip(width).find(|f| !f.is_empty()) {
            return Err(TextError::at(
                n,
                format!(
                    "{} fields, {width} columns are named (extra field {extra:?})",
                    fields.len()
                ),
            ));
        }
        for c in 0..width {
            let field = fields.get(c).copied().unwrap_or("");
            let value = if field.is_empty() {
                None
            } else {
                match number(field) {
                    Some(v) => Some(v),
                    None => match options.bad_fields {
                        BadFieldPolicy::Reject => {
                            return Err(TextError::in_column(
                                n,
                                &out.labels[c],
                                format!("{field:?} is not a number"),
                            ))
                        }
                        BadFieldPolicy::Missing => {
                            bad += 1;
                            if bad <= 5 {
                                out.warnings.push(format!(
                                    "line {n}, column {}: {field:?} is not a number, read as missing",
                                    out.labels[c]
                                ));
                            }
                            None
                        }
                    },
                }
            };
            out.columns[c].push(value);
        }
        out.row_lines.push(n);
    }
    if bad > 5 {
        out.warnings
            .push(format!("{bad} undecodable fields in all, read as missing"));
    }
    if out.row_lines.is_empty() {
        return Err(TextError::at(options.header_lines + 1, "no data rows"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(columns: Option<&[String]>) -> DelimitedOptions<'_> {
        DelimitedOptions {
            delimiter: Some('\t'),
            header_lines: 2,
            columns,
            bad_fields: BadFieldPolicy::Reject,
        }
    }

    #[test]
    fn crlf_header_lines_and_empty_trailing_fields() {
        let names = ["RF".to_string(), "FX".to_string()];
        let text = "File Name: 1Nmar.log\r\n\r\n0.5\t57.6\r\n-0.25\t57.5\r\n\t7.5\r\n\t\r\n";
        let d = parse_delimited(text, &opts(Some(&names))).unwrap();
        assert_eq!(d.header, ["File Name: 1Nmar.log", ""]);
        assert_eq!(
            d.column("RF").unwrap(),
            [Some(0.5), Some(-0.25), None, None]
        );
        assert_eq!(
            d.column("FX").unwrap(),
            [Some(57.6), Some(57.5), Some(7.5), None]
        );
        assert_eq!(d.row_lines, [3, 4, 5, 6]);
    }

    #[test]
    fn label_row_and_comma_separation() {
        let text = "# exported\n\ntime,knee\n0,1\n0.001,2\n";
        let d = parse_delimited(
            text,
            &DelimitedOptions {
                delimiter: Some(','),
                header_lines: 1,
                columns: None,
                bad_fields: BadFieldPolicy::Reject,
            },
        )
        .unwrap();
        assert_eq!(d.labels, ["time", "knee"]);
        assert_eq!(d.column("knee").unwrap(), [Some(1.0), Some(2.0)]);
    }

    #[test]
    fn bad_fields_reject_or_go_missing_by_policy() {
        let names = ["RF".to_string(), "FX".to_string()];
        let text = "h\nh\n0.5\t57.6\n\t7.5V\n";
        let e = parse_delimited(text, &opts(Some(&names))).unwrap_err();
        assert_eq!((e.line, e.column.as_deref()), (4, Some("FX")));
        assert!(e.message.contains("\"7.5V\" is not a number"));
        let mut o = opts(Some(&names));
        o.bad_fields = BadFieldPolicy::Missing;
        let d = parse_delimited(text, &o).unwrap();
        assert_eq!(d.column("FX").unwrap(), [Some(57.6), None]);
        assert!(d.warnings[0].starts_with("line 4, column FX"));
    }

    #[test]
    fn structural_errors_are_located() {
        let names = ["a".to_string()];
        let e = parse_delimited("h\nh\n1\t2\n", &opts(Some(&names))).unwrap_err();
        assert_eq!(e.line, 3);
        let e = parse_delimited("h", &opts(Some(&names))).unwrap_err();
        assert!(e.message.contains("ends inside its 2-line header"));
        let e = parse_delimited("h\nh\n", &opts(Some(&names))).unwrap_err();
        assert!(e.message.contains("no data rows"));
        assert_eq!(
            parse_delimited(" \n", &opts(None)).unwrap_err().message,
            "empty file"
        );
    }
}
