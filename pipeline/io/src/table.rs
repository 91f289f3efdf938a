//! Building Arrow record batches that must match a schema file column for column.

use std::sync::Arc;

use arrow_array::RecordBatch;
use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int32Array, Int64Array, StringArray};
use arrow_schema::{DataType, SchemaRef};

use crate::schema::arrow_schema;
use crate::IoError;

/// Collects the columns of one table and checks them against `schemas/<name>.json`:
/// a missing, extra, mistyped or misordered column is an error, so writers cannot drift.
pub struct TableBuilder {
    schema: SchemaRef,
    columns: Vec<(String, ArrayRef)>,
}

impl TableBuilder {
    /// A builder for `table`, checked against `schemas/<table>.json` by [`TableBuilder::finish`].
    pub fn new(table: &str) -> Self {
        Self {
            schema: arrow_schema(table),
            columns: Vec::new(),
        }
    }

    /// A table with a repeated field (`repeated_per` in its schema file), one column per item.
    pub fn with_items(table: &str, items: &[crate::schema::RepeatedItem]) -> Self {
        Self {
            schema: crate::schema::arrow_schema_with(table, items),
            columns: Vec::new(),
        }
    }

    /// Adds a column.
    pub fn column(mut self, name: &str, array: ArrayRef) -> Self {
        self.columns.push((name.to_string(), array));
        self
    }

    /// Adds a UTF-8 column.
    pub fn utf8<S: AsRef<str>>(self, name: &str, values: impl IntoIterator<Item = S>) -> Self {
        // Straight into the array's buffers: no String per row (a long table has tens of
        // millions of rows).
        let array = StringArray::from_iter_values(values);
        self.column(name, Arc::new(array))
    }

    /// One string repeated `len` times (subject and trial identifiers of a per-trial table).
    pub fn utf8_repeat(self, name: &str, value: &str, len: usize) -> Self {
        self.utf8(name, std::iter::repeat_n(value, len))
    }

    /// Adds a nullable UTF-8 column.
    pub fn opt_utf8<S: AsRef<str>>(
        self,
        name: &str,
        values: impl IntoIterator<Item = Option<S>>,
    ) -> Self {
        let mut builder = arrow_array::builder::StringBuilder::new();
        for value in values {
            match value {
                Some(s) => builder.append_value(s),
                None => builder.append_null(),
            }
        }
        self.column(name, Arc::new(builder.finish()))
    }

    /// Adds an `f64` column.
    pub fn f64(self, name: &str, values: Vec<f64>) -> Self {
        self.column(name, Arc::new(Float64Array::from(values)))
    }

    /// Adds a nullable `f64` column.
    pub fn opt_f64(self, name: &str, values: Vec<Option<f64>>) -> Self {
        self.column(name, Arc::new(Float64Array::from(values)))
    }

    /// Adds an `i64` column.
    pub fn i64(self, name: &str, values: Vec<i64>) -> Self {
        self.column(name, Arc::new(Int64Array::from(values)))
    }

    /// Adds a nullable `i64` column.
    pub fn opt_i64(self, name: &str, values: Vec<Option<i64>>) -> Self {
        self.column(name, Arc::new(Int64Array::from(values)))
    }

    /// Adds a nullable `i32` column.
    pub fn opt_i32(self, name: &str, values: Vec<Option<i32>>) -> Self {
        self.column(name, Arc::new(Int32Array::from(values)))
    }

    /// Adds a boolean column.
    pub fn bool(self, name: &str, values: Vec<bool>) -> Self {
        self.column(name, Arc::new(BooleanArray::from(values)))
    }

    /// The record batch, or the schema drift: a missing, extra, mistyped or wrongly nullable column.
    pub fn finish(self) -> Result<RecordBatch, IoError> {
        let table = self
            .schema
            .metadata()
            .get("emgpipe.schema")
            .cloned()
            .unwrap_or_default();
        let drift = |message: String| IoError::SchemaDrift {
            table: table.clone(),
            message,
        };
        if self.columns.len() != self.schema.fields().len() {
            let given: Vec<_> = self.columns.iter().map(|(n, _)| n.as_str()).collect();
            let expected: Vec<_> = self
                .schema
                .fields()
                .iter()
                .map(|f| f.name().as_str())
                .collect();
            return Err(drift(format!("columns {given:?}, schema has {expected:?}")));
        }
        for ((name, array), field) in self.columns.iter().zip(self.schema.fields()) {
            if name != field.name() {
                return Err(drift(format!(
                    "column {name} where the schema has {}",
                    field.name()
                )));
            }
            let expected: &DataType = field.data_type();
            if array.data_type() != expected {
                return Err(drift(format!(
                    "column {name} is {}, schema says {expected}",
                    array.data_type()
                )));
            }
            if !field.is_nullable() && array.null_count() > 0 {
                return Err(drift(format!(
                    "column {name} has nulls but is not nullable"
                )));
            }
        }
        let arrays = self.columns.into_iter().map(|(_, a)| a).collect();
        RecordBatch::try_new(self.schema.clone(), arrays).map_err(|e| drift(e.to_string()))
    }
}

/// Adds one column per listed field of every row, each column named as its field, so a
/// column's name and its source are written once and cannot drift apart.
///
/// `field_columns!(builder, rows, |row| source; kind: field, field; kind: field)`: `rows` is
/// iterated by reference, `source` is the struct whose (`Copy`) fields are listed (`|r| r` or
/// `|r| r.summary`), and each `kind` is a [`TableBuilder`] method that takes a `Vec`
/// (`f64`, `opt_f64`, `i64`, `bool`, …). A column whose name differs from its field, or
/// whose value is computed, is added with the method itself.
///
/// ```
/// use emgpipe_io::{field_columns, TableBuilder};
/// struct Peak {
///     active_stiffness_nm_per_rad: f64,
///     peak_omega_rad_per_s: f64,
///     peak_db: f64,
/// }
/// let rows = [Peak {
///     active_stiffness_nm_per_rad: 50.0,
///     peak_omega_rad_per_s: 9.0,
///     peak_db: 3.0,
/// }];
/// let batch = field_columns!(TableBuilder::new("analysis_peaks"), rows, |r| r;
///     f64: active_stiffness_nm_per_rad, peak_omega_rad_per_s, peak_db)
/// .finish()
/// .unwrap();
/// assert_eq!(batch.num_rows(), 1);
/// ```
#[macro_export]
macro_rules! field_columns {
    (
        $builder:expr, $rows:expr, |$row:ident| $source:expr
        $(; $kind:ident: $($field:ident),+ $(,)?)+ $(;)?
    ) => {
        $builder $($(
            .$kind(stringify!($field), $rows.iter().map(|$row| $source.$field).collect())
        )+)+
    };
}

/// Adds one column per listed field of a struct of columns (a trial's series), each named as
/// its field: `series_columns!(builder, trial; f64: time_s, knee_angle_rad; bool: interpolated)`
/// adds `.f64("time_s", trial.time_s.clone())` and so on. With a function after the series,
/// each column is that function of a reference to its field:
/// `series_columns!(builder, run, |v| optional(v, n); opt_f64: exo_angle_rad)`.
#[macro_export]
macro_rules! series_columns {
    ($builder:expr, $series:expr, $map:expr $(; $kind:ident: $($field:ident),+ $(,)?)+ $(;)?) => {
        $builder $($(
            .$kind(stringify!($field), ($map)(&$series.$field))
        )+)+
    };
    ($builder:expr, $series:expr $(; $kind:ident: $($field:ident),+ $(,)?)+ $(;)?) => {
        $builder $($(
            .$kind(stringify!($field), $series.$field.clone())
        )+)+
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder(time_name: &str) -> TableBuilder {
        TableBuilder::new("raw_encoder")
            .utf8_repeat("subject_id", "S", 1)
            .utf8_repeat("trial_id", "T", 1)
            .i64("sample_index", vec![0])
            .f64(time_name, vec![0.0])
            .opt_f64("knee_angle_rad", vec![Some(0.0)])
            .opt_f64("motor_position_rad", vec![None])
    }

    /// The columns after `spring_deflection_rad`, all null.
    fn rest(builder: TableBuilder) -> TableBuilder {
        builder
            .opt_f64("knee_moment_nm", vec![None])
            .opt_f64("hip_flexion_rad", vec![None])
            .opt_f64("ankle_angle_rad", vec![None])
    }

    /// The macros build the same batch as the methods they stand for, and still meet the
    /// schema check (a wrong field name is a compile error; a misordered or mistyped column, a
    /// drift error).
    #[test]
    fn field_and_series_columns_equal_the_methods() {
        struct Series {
            sample_index: Vec<i64>,
            time_s: Vec<f64>,
            knee_angle_rad: Vec<f64>,
        }
        let series = Series {
            sample_index: vec![0, 1],
            time_s: vec![0.0, 0.01],
            knee_angle_rad: vec![0.5, f64::NAN],
        };
        struct Row {
            motor_position_rad: Option<f64>,
            spring_deflection_rad: Option<f64>,
        }
        let rows = [
            Row {
                motor_position_rad: None,
                spring_deflection_rad: Some(0.25),
            },
            Row {
                motor_position_rad: Some(-1.0),
                spring_deflection_rad: None,
            },
        ];
        let head = || {
            TableBuilder::new("raw_encoder")
                .utf8_repeat("subject_id", "S", 2)
                .utf8_repeat("trial_id", "T", 2)
        };
        let tail = |b: TableBuilder| {
            b.opt_f64("knee_moment_nm", vec![None; 2])
                .opt_f64("hip_flexion_rad", vec![None; 2])
                .opt_f64("ankle_angle_rad", vec![None; 2])
        };
        let finite = |v: &Vec<f64>| v.iter().map(|x| x.is_finite().then_some(*x)).collect();
        let by_macro = series_columns!(head(), series; i64: sample_index; f64: time_s);
        let by_macro = series_columns!(by_macro, series, finite; opt_f64: knee_angle_rad);
        let by_macro = field_columns!(by_macro, rows, |r| r;
            opt_f64: motor_position_rad, spring_deflection_rad);
        let by_method = head()
            .i64("sample_index", vec![0, 1])
            .f64("time_s", vec![0.0, 0.01])
            .opt_f64("knee_angle_rad", vec![Some(0.5), None])
            .opt_f64("motor_position_rad", vec![None, Some(-1.0)])
            .opt_f64("spring_deflection_rad", vec![Some(0.25), None]);
        assert_eq!(
            tail(by_macro).finish().unwrap(),
            tail(by_method).finish().unwrap()
        );
        let misordered = series_columns!(head(), series; f64: time_s; i64: sample_index);
        let misordered = series_columns!(misordered, series, finite; opt_f64: knee_angle_rad);
        let misordered = field_columns!(misordered, rows, |r| r;
            opt_f64: motor_position_rad, spring_deflection_rad);
        let error = tail(misordered).finish().unwrap_err().to_string();
        assert!(
            error.contains("column time_s where the schema has sample_index"),
            "{error}"
        );
    }

    #[test]
    fn a_complete_table_matches_its_schema() {
        let batch = rest(encoder("time_s").opt_f64("spring_deflection_rad", vec![None]))
            .finish()
            .unwrap();
        assert_eq!(batch.schema(), arrow_schema("raw_encoder"));
    }

    #[test]
    fn drift_is_refused_with_the_column_named() {
        let missing = encoder("time_s").finish().unwrap_err().to_string();
        assert!(
            missing.contains("raw_encoder") && missing.contains("spring_deflection_rad"),
            "{missing}"
        );
        let renamed = rest(encoder("t").opt_f64("spring_deflection_rad", vec![None]))
            .finish()
            .unwrap_err()
            .to_string();
        assert!(
            renamed.contains("column t where the schema has time_s"),
            "{renamed}"
        );
        let retyped = rest(encoder("time_s").i64("spring_deflection_rad", vec![1]))
            .finish()
            .unwrap_err()
            .to_string();
        assert!(
            retyped.contains("spring_deflection_rad is Int64"),
            "{retyped}"
        );
        let nulls = rest(
            TableBuilder::new("raw_encoder")
                .opt_utf8("subject_id", vec![None::<&str>])
                .utf8_repeat("trial_id", "T", 1)
                .i64("sample_index", vec![0])
                .f64("time_s", vec![0.0])
                .opt_f64("knee_angle_rad", vec![None])
                .opt_f64("motor_position_rad", vec![None])
                .opt_f64("spring_deflection_rad", vec![None]),
        )
        .finish()
        .unwrap_err()
        .to_string();
        assert!(nulls.contains("subject_id has nulls"), "{nulls}");
    }
}
