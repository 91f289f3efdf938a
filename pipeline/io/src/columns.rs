//! Reading typed columns back out of the project's own tables, with errors that name the file
//! and column.

use std::path::Path;

use arrow_array::RecordBatch;
use arrow_array::{Array, BooleanArray, Float64Array, Int64Array, StringArray};

use crate::{read_parquet, IoError};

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
