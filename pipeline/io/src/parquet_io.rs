//! Parquet output: zstd, written atomically (temporary file in the same folder, then rename),
//! with provenance in the file's key–value metadata.

use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use arrow::record_batch::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::IoError;

/// Version string written into every output.
pub const TOOL_VERSION: &str = concat!("emgpipe ", env!("CARGO_PKG_VERSION"));

/// An input file and its content hash.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputDigest {
    pub path: String,
    pub sha256: String,
}

/// Where an output came from: tool version, the configuration that produced it, and its inputs.
/// No wall-clock time is recorded, so identical inputs and configuration give identical bytes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub stage: String,
    pub config: serde_json::Value,
    pub inputs: Vec<InputDigest>,
}

impl Provenance {
    pub fn new(stage: &str, config: serde_json::Value) -> Self {
        Self {
            stage: stage.to_string(),
            config,
            inputs: Vec::new(),
        }
    }

    pub fn with_input(mut self, path: impl Into<String>, sha256: impl Into<String>) -> Self {
        self.inputs.push(InputDigest {
            path: path.into(),
            sha256: sha256.into(),
        });
        self
    }

    fn key_values(&self, table: &str) -> Vec<KeyValue> {
        vec![
            KeyValue::new("emgpipe.version".to_string(), TOOL_VERSION.to_string()),
            KeyValue::new("emgpipe.table".to_string(), table.to_string()),
            KeyValue::new("emgpipe.stage".to_string(), self.stage.clone()),
            KeyValue::new("emgpipe.config".to_string(), self.config.to_string()),
            KeyValue::new(
                "emgpipe.inputs".to_string(),
                serde_json::to_string(&self.inputs).expect("digests serialize"),
            ),
        ]
    }
}

/// SHA-256 of a byte slice, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file's content, streamed.
pub fn sha256_file(path: &Path) -> Result<String, IoError> {
    let mut file = File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buffer).map_err(|e| IoError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

/// Writes `batches` (all of one table) to `path` atomically, zstd-compressed, with provenance.
pub fn write_parquet(
    path: &Path,
    batches: &[RecordBatch],
    provenance: &Provenance,
) -> Result<(), IoError> {
    let first = batches.first().ok_or_else(|| IoError::Invalid {
        path: path.display().to_string(),
        message: "no record batch to write".into(),
    })?;
    let schema = first.schema();
    let table = schema
        .metadata()
        .get("emgpipe.schema")
        .cloned()
        .unwrap_or_default();
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| IoError::io(parent, e))?;
    }
    let temporary = temporary_path(path);
    let result = (|| {
        let file = File::create(&temporary).map_err(|e| IoError::io(&temporary, e))?;
        let mut properties = WriterProperties::builder()
            .set_compression(Compression::ZSTD(
                ZstdLevel::try_new(3).expect("valid zstd level"),
            ))
            .set_created_by(TOOL_VERSION.to_string())
            .set_key_value_metadata(Some(provenance.key_values(&table)));
        // Sampled signals are smooth but their low mantissa bits are noise-like: splitting the
        // bytes of each double into streams lets zstd find the redundancy in the high bytes.
        for field in schema.fields() {
            if field.data_type() == &arrow::datatypes::DataType::Float64 {
                let column = ColumnPath::from(field.name().as_str());
                properties = properties
                    .set_column_dictionary_enabled(column.clone(), false)
                    .set_column_encoding(column, Encoding::BYTE_STREAM_SPLIT);
            }
        }
        let properties = properties.build();
        let mut writer =
            ArrowWriter::try_new(BufWriter::new(file), schema.clone(), Some(properties))
                .map_err(|e| IoError::parquet(&temporary, e))?;
        for batch in batches {
            writer
                .write(batch)
                .map_err(|e| IoError::parquet(&temporary, e))?;
        }
        let inner = writer
            .into_inner()
            .map_err(|e| IoError::parquet(&temporary, e))?;
        let file = inner
            .into_inner()
            .map_err(|e| IoError::io(&temporary, e.into_error()))?;
        file.sync_all().map_err(|e| IoError::io(&temporary, e))?;
        std::fs::rename(&temporary, path).map_err(|e| IoError::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    result
}

/// Writes bytes to a temporary sibling of `path`, then renames it into place, so a reader never
/// sees a half-written file.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| IoError::io(parent, e))?;
    }
    let temporary = temporary_path(path);
    let result = std::fs::write(&temporary, bytes)
        .map_err(|e| IoError::io(&temporary, e))
        .and_then(|_| std::fs::rename(&temporary, path).map_err(|e| IoError::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    result
}

fn temporary_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Reads a whole Parquet file into record batches.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, IoError> {
    let file = File::open(path).map_err(|e| IoError::io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| IoError::parquet(path, e))?
        .build()
        .map_err(|e| IoError::parquet(path, e))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| IoError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })
}

/// The key–value metadata of a Parquet file.
pub fn read_parquet_metadata(path: &Path) -> Result<Vec<(String, String)>, IoError> {
    let file = File::open(path).map_err(|e| IoError::io(path, e))?;
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| IoError::parquet(path, e))?;
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .cloned()
        .unwrap_or_default();
    Ok(kv
        .into_iter()
        .map(|k| (k.key, k.value.unwrap_or_default()))
        .collect())
}
