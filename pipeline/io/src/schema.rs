//! Table schemas: the JSON files in `schemas/` are the source of truth; this module loads them.

use std::collections::HashMap;
use std::sync::{Arc, OnceLock};

use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use serde::Deserialize;

/// One column of a table schema file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FieldSpec {
    pub name: String,
    #[serde(rename = "type")]
    pub data_type: String,
    pub nullable: bool,
    #[serde(default)]
    pub unit: Option<String>,
    pub description: String,
}

/// A table schema file (`schemas/<name>.json`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TableSchema {
    pub name: String,
    pub version: u32,
    pub description: String,
    pub partitioning: String,
    pub fields: Vec<FieldSpec>,
}

macro_rules! schema_files {
    ($($name:literal),* $(,)?) => {
        /// Every schema file, embedded at build time so a binary never runs with a stale copy.
        pub const SCHEMA_FILES: &[(&str, &str)] = &[
            $(($name, include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../schemas/", $name, ".json")))),*
        ];
    };
}

schema_files!(
    "trial_manifest",
    "raw_emg",
    "raw_encoder",
    "raw_envelope",
    "raw_geometry",
    "ingest_report",
    "ground_truth_parameters",
    "ground_truth_subjects",
    "ground_truth_signals",
    "conditioned",
    "normalization",
    "calibration_parameters",
    "calibration_correlations",
    "calibration_trace",
    "calibration_summary",
    "calibration_selection",
    "validation_metrics",
    "validation_series",
    "validation_summary",
    "replay_series",
    "replay_summary",
);

fn registry() -> &'static HashMap<&'static str, (TableSchema, SchemaRef)> {
    static REGISTRY: OnceLock<HashMap<&'static str, (TableSchema, SchemaRef)>> = OnceLock::new();
    REGISTRY.get_or_init(|| {
        SCHEMA_FILES
            .iter()
            .map(|(name, text)| {
                let spec: TableSchema = serde_json::from_str(text).unwrap_or_else(|e| {
                    panic!("schemas/{name}.json is not a valid schema file: {e}")
                });
                assert_eq!(
                    spec.name, *name,
                    "schemas/{name}.json names itself {}",
                    spec.name
                );
                let arrow = Arc::new(spec.to_arrow());
                (*name, (spec, arrow))
            })
            .collect()
    })
}

/// The schema named `name`; panics on an unknown name, which is a programming error.
pub fn table_schema(name: &str) -> &'static TableSchema {
    &registry()
        .get(name)
        .unwrap_or_else(|| panic!("no schema file schemas/{name}.json"))
        .0
}

/// The Arrow schema of table `name`, with the schema name and version in its metadata.
pub fn arrow_schema(name: &str) -> SchemaRef {
    registry()
        .get(name)
        .unwrap_or_else(|| panic!("no schema file schemas/{name}.json"))
        .1
        .clone()
}

fn data_type(name: &str) -> DataType {
    match name {
        "utf8" => DataType::Utf8,
        "float64" => DataType::Float64,
        "int64" => DataType::Int64,
        "int32" => DataType::Int32,
        "bool" => DataType::Boolean,
        other => panic!("unsupported type {other} in a schema file"),
    }
}

impl TableSchema {
    pub fn to_arrow(&self) -> Schema {
        let fields: Vec<Field> = self
            .fields
            .iter()
            .map(|f| {
                let mut metadata = HashMap::new();
                if let Some(unit) = &f.unit {
                    metadata.insert("unit".to_string(), unit.clone());
                }
                Field::new(&f.name, data_type(&f.data_type), f.nullable).with_metadata(metadata)
            })
            .collect();
        let metadata = HashMap::from([
            ("emgpipe.schema".to_string(), self.name.clone()),
            (
                "emgpipe.schema_version".to_string(),
                self.version.to_string(),
            ),
        ]);
        Schema::new(fields).with_metadata(metadata)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_file_loads_and_has_unique_columns() {
        for (name, _) in SCHEMA_FILES {
            let spec = table_schema(name);
            assert!(spec.version >= 1);
            let mut names: Vec<_> = spec.fields.iter().map(|f| f.name.as_str()).collect();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), spec.fields.len(), "duplicate column in {name}");
            assert_eq!(arrow_schema(name).fields().len(), spec.fields.len());
        }
    }

    #[test]
    fn every_file_in_the_schemas_folder_is_registered() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../schemas");
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
                assert!(
                    SCHEMA_FILES.iter().any(|(n, _)| *n == stem),
                    "schemas/{stem}.json is not embedded by schema_files!"
                );
            }
        }
    }
}
