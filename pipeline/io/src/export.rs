//! Exports of the pipeline's tables for the field's other tools.
//!
//! - **MCAP** ([`table_to_mcap`]): one JSON message per row on one topic, with a JSON Schema
//!   generated from the table's Arrow schema in the file, log time = the row's `time_s`. Foxglove
//!   and the official readers open it; a conditioned trial or a replayed run then plots next to
//!   the original exoskeleton log.
//! - **OpenSim storage** ([`storage_text`]): a version-1 `.sto` with a `time` column, as OpenSim
//!   writes inverse-dynamics results, so a calibrated torque overlays its `id.sto` in the GUI.

use std::collections::BTreeMap;

use arrow_array::RecordBatch;
use arrow_array::{Array, BooleanArray, Float64Array, Int32Array, Int64Array, StringArray};
use arrow_schema::DataType;

/// A table's rows as MCAP bytes: zstd chunks, one channel `topic` (message encoding `json`,
/// schema `schema_name` in `jsonschema`), file metadata record `emgpipe.export` = `metadata`.
/// `time_column` gives each message's log and publish time (seconds from the file's start; it
/// must be finite and non-decreasing). Nulls and non-finite numbers are left out of a message
/// (JSON has no NaN). Errors name the column and row.
pub fn table_to_mcap(
    batch: &RecordBatch,
    time_column: &str,
    topic: &str,
    schema_name: &str,
    metadata: BTreeMap<String, String>,
) -> Result<Vec<u8>, String> {
    let time = batch
        .column_by_name(time_column)
        .and_then(|c| c.as_any().downcast_ref::<Float64Array>())
        .ok_or_else(|| format!("no float64 column {time_column}"))?;
    let schema = json_schema(batch, schema_name);
    let mcap_error = |e: mcap::McapError| format!("MCAP: {e}");
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .library(concat!("emgpipe ", env!("CARGO_PKG_VERSION")))
            .create(&mut out)
            .map_err(mcap_error)?;
        let schema_id = writer
            .add_schema(schema_name, "jsonschema", schema.to_string().as_bytes())
            .map_err(mcap_error)?;
        let channel = writer
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(mcap_error)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "emgpipe.export".into(),
                metadata,
            })
            .map_err(mcap_error)?;
        let mut previous = 0u64;
        for row in 0..batch.num_rows() {
            let t = time.value(row);
            if !(t.is_finite() && t >= 0.0) {
                return Err(format!(
                    "{time_column} at row {row} is {t}: not a time from 0 on"
                ));
            }
            let ns = (t * 1e9).round() as u64;
            if ns < previous {
                return Err(format!("{time_column} goes back at row {row} ({t} s)"));
            }
            previous = ns;
            let message = row_json(batch, row);
            writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: row as u32,
                        log_time: ns,
                        publish_time: ns,
                    },
                    message.to_string().as_bytes(),
                )
                .map_err(mcap_error)?;
        }
        writer.finish().map_err(mcap_error)?;
    }
    Ok(out.into_inner())
}

/// The JSON Schema of a table's rows: one property per column, typed from its Arrow type.
fn json_schema(batch: &RecordBatch, title: &str) -> serde_json::Value {
    let properties: serde_json::Map<String, serde_json::Value> = batch
        .schema()
        .fields()
        .iter()
        .map(|f| {
            let kind = match f.data_type() {
                DataType::Float64 => "number",
                DataType::Int64 | DataType::Int32 => "integer",
                DataType::Boolean => "boolean",
                _ => "string",
            };
            (f.name().clone(), serde_json::json!({ "type": kind }))
        })
        .collect();
    serde_json::json!({ "title": title, "type": "object", "properties": properties })
}

/// One row as a JSON object of its present values.
fn row_json(batch: &RecordBatch, row: usize) -> serde_json::Value {
    let mut object = serde_json::Map::new();
    for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
        if column.is_null(row) {
            continue;
        }
        let any = column.as_any();
        let value = if let Some(a) = any.downcast_ref::<Float64Array>() {
            let v = a.value(row);
            if !v.is_finite() {
                continue;
            }
            serde_json::json!(v)
        } else if let Some(a) = any.downcast_ref::<Int64Array>() {
            serde_json::json!(a.value(row))
        } else if let Some(a) = any.downcast_ref::<Int32Array>() {
            serde_json::json!(a.value(row))
        } else if let Some(a) = any.downcast_ref::<BooleanArray>() {
            serde_json::json!(a.value(row))
        } else if let Some(a) = any.downcast_ref::<StringArray>() {
            serde_json::json!(a.value(row))
        } else {
            continue;
        };
        object.insert(field.name().clone(), value);
    }
    serde_json::Value::Object(object)
}

/// An OpenSim version-1 storage file: `name` on the first line, `time` then one column per
/// `(label, values)`, every value written in Rust's shortest round-trip form. NaN is written as
/// `NaN`, which OpenSim reads.
pub fn storage_text(name: &str, time_s: &[f64], columns: &[(String, Vec<f64>)]) -> String {
    let mut text = format!(
        "{name}\nversion=1\nnRows={}\nnColumns={}\ninDegrees=no\nendheader\ntime",
        time_s.len(),
        columns.len() + 1
    );
    for (label, _) in columns {
        text.push('\t');
        text.push_str(label);
    }
    text.push('\n');
    for (k, t) in time_s.iter().enumerate() {
        text.push_str(&format!("{t}"));
        for (_, values) in columns {
            text.push_str(&format!("\t{}", values[k]));
        }
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn an_exported_table_reads_back_with_its_schema_times_and_values() {
        let batch = RecordBatch::try_from_iter([
            (
                "time_s",
                Arc::new(Float64Array::from(vec![0.0, 0.001, 0.002])) as Arc<dyn Array>,
            ),
            (
                "knee_angle_rad",
                Arc::new(Float64Array::from(vec![Some(0.1), None, Some(f64::NAN)])),
            ),
            ("trial_id", Arc::new(StringArray::from(vec!["T01"; 3]))),
        ])
        .unwrap();
        let bytes =
            table_to_mcap(&batch, "time_s", "/emgpipe/test", "Test", BTreeMap::new()).unwrap();
        let messages: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        assert_eq!(messages.len(), 3);
        assert_eq!(messages[1].log_time, 1_000_000);
        assert_eq!(messages[0].channel.topic, "/emgpipe/test");
        let schema = messages[0].channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let first: serde_json::Value = serde_json::from_slice(&messages[0].data).unwrap();
        assert_eq!(first["knee_angle_rad"], 0.1);
        assert_eq!(first["trial_id"], "T01");
        let second: serde_json::Value = serde_json::from_slice(&messages[1].data).unwrap();
        assert!(second.get("knee_angle_rad").is_none());
        let going_back = RecordBatch::try_from_iter([(
            "time_s",
            Arc::new(Float64Array::from(vec![0.5, 0.4])) as Arc<dyn Array>,
        )])
        .unwrap();
        let e = table_to_mcap(&going_back, "time_s", "/t", "T", BTreeMap::new()).unwrap_err();
        assert!(e.contains("row 1"), "{e}");
    }

    #[test]
    fn a_storage_file_has_opensims_header_and_columns() {
        let text = storage_text(
            "model torque",
            &[0.0, 0.01],
            &[("knee_angle_r_moment".into(), vec![1.5, -2.25])],
        );
        assert!(text.starts_with("model torque\nversion=1\nnRows=2\nnColumns=2\n"));
        assert!(text.contains("endheader\ntime\tknee_angle_r_moment\n0\t1.5\n0.01\t-2.25\n"));
    }
}
