//! Reading typed columns back out of the project's own tables, with errors that name the file
//! and column.

use std::path::Path;

use arrow_array::RecordBatch;
use arrow_array::{Array, BooleanArray, Float64Array, Int64Array, StringArray};

use crate::{read_parquet, IoError};

/// The (x, y) pairs of two same-clock columns where both values are finite: nulls read back
/// as NaN, so this is what a metric or a plot of two columns may use.
pub fn finite_pairs(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    x.iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .collect()
}

/// A whole Parquet file as one batch.
pub fn read_table(path: &Path) -> Result<RecordBatch, IoError> {
    let batches = read_parquet(path)?;
    let invalid = |message: String| IoError::Invalid {
        path: path.display().to_string(),
        message,
    };
    let schema = batches
        .first()
        .map(|b| b.schema())
        .ok_or_else(|| invalid("the file holds no record batch".into()))?;
    arrow_select::concat::concat_batches(&schema, &batches).map_err(|e| invalid(e.to_string()))
}

fn typed<'a, T: 'static>(
    batch: &'a RecordBatch,
    name: &str,
    origin: &str,
) -> Result<&'a T, String> {
    batch
        .column_by_name(name)
        .ok_or_else(|| format!("{origin}: no column {name}"))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| {
            format!(
                "{origin}: column {name} has type {}",
                batch
                    .column_by_name(name)
                    .map(|c| c.data_type().to_string())
                    .unwrap_or_default()
            )
        })
}

/// A float64 column; nulls become NaN.
pub fn f64_values(batch: &RecordBatch, name: &str, origin: &str) -> Result<Vec<f64>, String> {
    let a = typed::<Float64Array>(batch, name, origin)?;
    Ok(a.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}

/// A nullable float64 column, nulls kept as `None`.
pub fn opt_f64_values(
    batch: &RecordBatch,
    name: &str,
    origin: &str,
) -> Result<Vec<Option<f64>>, String> {
    Ok(typed::<Float64Array>(batch, name, origin)?.iter().collect())
}

/// The `i64` column `name` of `batch`; `origin` names the file in errors.
pub fn i64_values(batch: &RecordBatch, name: &str, origin: &str) -> Result<Vec<i64>, String> {
    let a = typed::<Int64Array>(batch, name, origin)?;
    if a.null_count() > 0 {
        return Err(format!("{origin}: column {name} has nulls"));
    }
    Ok(a.values().to_vec())
}

/// A boolean column; nulls become false.
pub fn bool_values(batch: &RecordBatch, name: &str, origin: &str) -> Result<Vec<bool>, String> {
    let a = typed::<BooleanArray>(batch, name, origin)?;
    Ok(a.iter().map(|v| v.unwrap_or(false)).collect())
}

/// A utf8 column; nulls become None.
pub fn str_values(
    batch: &RecordBatch,
    name: &str,
    origin: &str,
) -> Result<Vec<Option<String>>, String> {
    let a = typed::<StringArray>(batch, name, origin)?;
    Ok(a.iter().map(|v| v.map(str::to_string)).collect())
}

/// A table read whole, its columns looked up by name, the file named in every error: how later
/// stages and the report read the small tables (calibration results, metrics, summaries,
/// per-trial series) back.
pub struct TableColumns {
    batch: RecordBatch,
    origin: String,
}

impl TableColumns {
    /// Reads the Parquet file at `path` ([`read_table`]).
    pub fn read(path: &Path) -> Result<Self, String> {
        Ok(Self {
            batch: read_table(path).map_err(|e| e.to_string())?,
            origin: path.display().to_string(),
        })
    }

    /// The whole batch.
    pub fn batch(&self) -> &RecordBatch {
        &self.batch
    }

    /// The file, as errors name it.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Whether the table has a column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.batch.schema().column_with_name(name).is_some()
    }

    /// A float64 column, nulls as NaN ([`f64_values`]).
    pub fn f64(&self, name: &str) -> Result<Vec<f64>, String> {
        f64_values(&self.batch, name, &self.origin)
    }

    /// A nullable float64 column ([`opt_f64_values`]).
    pub fn opt_f64(&self, name: &str) -> Result<Vec<Option<f64>>, String> {
        opt_f64_values(&self.batch, name, &self.origin)
    }

    /// An int64 column without nulls ([`i64_values`]).
    pub fn i64(&self, name: &str) -> Result<Vec<i64>, String> {
        i64_values(&self.batch, name, &self.origin)
    }

    /// A boolean column, nulls as false ([`bool_values`]).
    pub fn bool(&self, name: &str) -> Result<Vec<bool>, String> {
        bool_values(&self.batch, name, &self.origin)
    }

    /// A utf8 column, nulls as `None` ([`str_values`]).
    pub fn opt_text(&self, name: &str) -> Result<Vec<Option<String>>, String> {
        str_values(&self.batch, name, &self.origin)
    }

    /// A utf8 column, nulls as empty strings.
    pub fn text(&self, name: &str) -> Result<Vec<String>, String> {
        Ok(self
            .opt_text(name)?
            .into_iter()
            .map(Option::unwrap_or_default)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::TableColumns;
    use crate::{write_parquet, Provenance, TableBuilder};

    #[test]
    fn table_columns_read_back_by_name_and_name_the_file_in_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("analysis_peaks.parquet");
        let batch = TableBuilder::new("analysis_peaks")
            .f64("active_stiffness_nm_per_rad", vec![10.0, 20.0])
            .f64("peak_omega_rad_per_s", vec![3.0, f64::NAN])
            .f64("peak_db", vec![1.5, 2.5])
            .finish()
            .unwrap();
        write_parquet(
            &path,
            &[batch],
            &Provenance::new("analyze", serde_json::json!({})),
        )
        .unwrap();
        let table = TableColumns::read(&path).unwrap();
        assert_eq!(table.f64("peak_db").unwrap(), [1.5, 2.5]);
        assert!(table.f64("peak_omega_rad_per_s").unwrap()[1].is_nan());
        assert!(table.has("peak_db") && !table.has("peak_deg"));
        let missing = table.f64("peak_deg").unwrap_err();
        assert!(
            missing.contains(&path.display().to_string()) && missing.contains("no column peak_deg"),
            "{missing}"
        );
        let mistyped = table.text("peak_db").unwrap_err();
        assert!(
            mistyped.contains("column peak_db has type Float64"),
            "{mistyped}"
        );
        let absent = dir.path().join("none.parquet");
        let unread = TableColumns::read(&absent).err().unwrap();
        assert!(unread.contains("none.parquet"), "{unread}");
    }

    #[test]
    fn finite_pairs_drop_a_pair_when_either_value_is_not_finite() {
        let x = [0.0, 1.0, f64::NAN, 3.0, 4.0];
        let y = [10.0, f64::INFINITY, 12.0, 13.0];
        assert_eq!(super::finite_pairs(&x, &y), [(0.0, 10.0), (3.0, 13.0)]);
    }
}
