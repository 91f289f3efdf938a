//! Table schemas: the JSON files in `schemas/` are the source of truth; this module loads them.

use std::collections::HashMap;
use std::sync::{Arc, OnceLock};

use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde::Deserialize;

/// One column of a table schema file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FieldSpec {
    /// The column's name.
    pub name: String,
    /// Its Arrow type: `utf8`, `float64`, `int64`, `int32` or `bool`.
    #[serde(rename = "type")]
    pub data_type: String,
    /// Whether it may hold nulls.
    pub nullable: bool,
    /// Its physical unit, when it has one.
    #[serde(default)]
    pub unit: Option<String>,
    /// What it holds.
    pub description: String,
    /// A field written once per item of a per-file list (`"channel"`: one column per EMG
    /// channel of the trial): `name` is then a template with `{channel}` where the item goes,
    /// and each column carries the item in its Arrow field metadata (`emgpipe.channel`).
    #[serde(default)]
    pub repeated_per: Option<String>,
}

impl FieldSpec {
    /// The column name of one item of a repeated field.
    pub fn instance_name(&self, item: &str) -> String {
        match &self.repeated_per {
            Some(per) => self.name.replace(&format!("{{{per}}}"), item),
            None => self.name.clone(),
        }
    }

    /// The item a column name holds, if it is an instance of this repeated field.
    pub fn item_of<'a>(&self, column: &'a str) -> Option<&'a str> {
        let per = self.repeated_per.as_ref()?;
        let (prefix, suffix) = self.name.split_once(&format!("{{{per}}}"))?;
        column
            .strip_prefix(prefix)?
            .strip_suffix(suffix)
            .filter(|item| !item.is_empty())
    }

    fn to_arrow(&self, name: &str, extra: &[(String, String)]) -> Field {
        let mut metadata: HashMap<String, String> = extra.iter().cloned().collect();
        if let Some(unit) = &self.unit {
            metadata.insert("unit".to_string(), unit.clone());
        }
        Field::new(name, data_type(&self.data_type), self.nullable).with_metadata(metadata)
    }
}

/// A table schema file (`schemas/<name>.json`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TableSchema {
    /// The table's name (the schema file's stem).
    pub name: String,
    /// The schema's version, written into every file.
    pub version: u32,
    /// What the table holds.
    pub description: String,
    /// How files of the table are partitioned, e.g. `subject=<id>/trial=<id>.parquet`.
    pub partitioning: String,
    /// The columns.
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
    "analysis_frequency_response",
    "analysis_peaks",
    "analysis_poles",
    "analysis_stability",
    "analysis_mu",
    "analysis_design_map",
    "analysis_design",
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

/// One item of a repeated field: its name (e.g. the channel) and extra field metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct RepeatedItem {
    /// The item's name (e.g. the channel), the column's suffix.
    pub item: String,
    /// Field metadata of the item's column.
    pub metadata: Vec<(String, String)>,
}

impl TableSchema {
    /// The Arrow schema of a table without repeated fields (or with none of their items).
    pub fn to_arrow(&self) -> Schema {
        self.to_arrow_with(&[])
    }

    /// The Arrow schema with each repeated field expanded into one column per item, in the
    /// items' order, at the field's place; each column's metadata holds its item
    /// (`emgpipe.<repeated_per>`) and the item's own metadata.
    pub fn to_arrow_with(&self, items: &[RepeatedItem]) -> Schema {
        let mut fields = Vec::new();
        for spec in &self.fields {
            match &spec.repeated_per {
                None => fields.push(spec.to_arrow(&spec.name, &[])),
                Some(per) => {
                    for item in items {
                        let mut extra = vec![(format!("emgpipe.{per}"), item.item.clone())];
                        extra.extend(item.metadata.iter().cloned());
                        fields.push(spec.to_arrow(&spec.instance_name(&item.item), &extra));
                    }
                }
            }
        }
        let metadata = HashMap::from([
            ("emgpipe.schema".to_string(), self.name.clone()),
            (
                "emgpipe.schema_version".to_string(),
                self.version.to_string(),
            ),
        ]);
        Schema::new(fields).with_metadata(metadata)
    }

    /// The schema a written file of this table must have, given its columns: repeated
    /// fields expanded with the items the file's columns name at their place (for checking
    /// a file against its schema file).
    pub fn expected_for(&self, columns: &[&str]) -> Schema {
        let fixed_before = self
            .fields
            .iter()
            .take_while(|f| f.repeated_per.is_none())
            .count();
        let items: Vec<RepeatedItem> = match self.fields.iter().find(|f| f.repeated_per.is_some()) {
            Some(repeated) => columns
                .iter()
                .skip(fixed_before)
                .map_while(|c| repeated.item_of(c))
                .map(|item| RepeatedItem {
                    item: item.to_string(),
                    metadata: Vec::new(),
                })
                .collect(),
            None => Vec::new(),
        };
        self.to_arrow_with(&items)
    }
}

/// The Arrow schema of table `name` with its repeated fields expanded for `items`.
pub fn arrow_schema_with(name: &str, items: &[RepeatedItem]) -> SchemaRef {
    Arc::new(table_schema(name).to_arrow_with(items))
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
            let repeated = spec
                .fields
                .iter()
                .filter(|f| f.repeated_per.is_some())
                .count();
            assert!(repeated <= 1, "{name}: one repeated field at most");
            assert_eq!(
                arrow_schema(name).fields().len(),
                spec.fields.len() - repeated
            );
        }
    }

    #[test]
    fn a_repeated_field_expands_per_item_and_is_recognized_back() {
        let spec = table_schema("raw_emg");
        let items: Vec<RepeatedItem> = ["emg_rf", "emg_vm"]
            .iter()
            .map(|c| RepeatedItem {
                item: c.to_string(),
                metadata: vec![("emgpipe.muscle".into(), "x".into())],
            })
            .collect();
        let schema = spec.to_arrow_with(&items);
        let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(
            names,
            [
                "subject_id",
                "trial_id",
                "sample_index",
                "time_s",
                "emg_rf_v",
                "emg_vm_v"
            ]
        );
        let field = schema.field(4);
        assert_eq!(field.metadata()["emgpipe.channel"], "emg_rf");
        assert_eq!(field.metadata()["emgpipe.muscle"], "x");
        assert_eq!(field.metadata()["unit"], "V");
        let expected = spec.expected_for(&names);
        assert_eq!(expected.fields().len(), 6);
        assert_eq!(expected.field(5).name(), "emg_vm_v");
        // A column that is no instance ends the repeated run.
        assert_eq!(spec.expected_for(&names[..4]).fields().len(), 4);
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
