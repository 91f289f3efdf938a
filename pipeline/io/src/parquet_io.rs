//! Parquet output: zstd, written atomically (temporary file in the same folder, then rename),
//! with provenance in the file's key–value metadata.

use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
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
    /// The file, relative to the output root or the data root.
    pub path: String,
    /// Its SHA-256, hex.
    pub sha256: String,
}

/// Where an output came from: tool version, the configuration that produced it, and its inputs.
/// No wall-clock time is recorded, so identical inputs and configuration give identical bytes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The stage that wrote the file.
    pub stage: String,
    /// The stage's resolved configuration.
    pub config: serde_json::Value,
    /// Every input read, in order.
    pub inputs: Vec<InputDigest>,
}

impl Provenance {
    /// Provenance of `stage` with `config` and no inputs yet.
    pub fn new(stage: &str, config: serde_json::Value) -> Self {
        Self {
            stage: stage.to_string(),
            config,
            inputs: Vec::new(),
        }
    }

    /// The provenance with one more input.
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
            if field.data_type() == &arrow_schema::DataType::Float64 {
                let column = ColumnPath::from(field.name().as_str());
                properties = properties
                    .set_column_dictionary_enabled(column.clone(), false)
                    .set_column_encoding(column, Encoding::BYTE_STREAM_SPLIT);
            }
        }
        let properties = properties.build();
        let inner = encode_parallel(BufWriter::new(file), batches, properties)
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

/// Writes `batches` as Parquet to `out`, the columns of each row group encoded in parallel
/// (rayon) and appended in column order: the bytes `ArrowWriter` writes alone, column after
/// column (a test holds them equal), in a fraction of the time for a long table. Row groups
/// hold `properties.max_row_group_row_count()` rows, as with `ArrowWriter`.
fn encode_parallel<W: std::io::Write + Send>(
    out: W,
    batches: &[RecordBatch],
    properties: WriterProperties,
) -> Result<W, parquet::errors::ParquetError> {
    use parquet::arrow::arrow_writer::compute_leaves;
    use rayon::prelude::*;
    let schema = batches[0].schema();
    // write_parquet sets no byte limit per row group, so ArrowWriter would cut by rows alone.
    debug_assert!(properties.max_row_group_bytes().is_none());
    let rows_per_group = properties
        .max_row_group_row_count()
        .unwrap_or(usize::MAX)
        .max(1);
    // ArrowWriter sets up the file (the Arrow schema in the metadata, the properties); its
    // lower half then takes the columns one row group at a time.
    let (mut writer, factory) =
        ArrowWriter::try_new(out, schema.clone(), Some(properties))?.into_serialized_writer()?;
    let mut group = 0;
    for batch in batches {
        let mut start = 0;
        while start < batch.num_rows() {
            let rows = (batch.num_rows() - start).min(rows_per_group);
            let slice = batch.slice(start, rows);
            let columns = factory.create_column_writers(group)?;
            let chunks: Vec<_> = columns
                .into_par_iter()
                .zip(slice.columns().par_iter().zip(schema.fields().par_iter()))
                .map(|(mut column, (array, field))| {
                    for leaf in compute_leaves(field, array)? {
                        column.write(&leaf)?;
                    }
                    column.close()
                })
                .collect::<Result<_, _>>()?;
            let mut row_group = writer.next_row_group()?;
            for chunk in chunks {
                chunk.append_to_row_group(&mut row_group)?;
            }
            row_group.close()?;
            start += rows;
            group += 1;
        }
    }
    writer.into_inner()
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

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{Float64Array, Int64Array, StringArray};
    use std::sync::Arc;

    /// Several row groups (a small group size), strings, integers and doubles with the
    /// properties `write_parquet` uses: the parallel encoding writes exactly what `ArrowWriter`
    /// writes column after column, on any thread count.
    #[test]
    fn parallel_column_encoding_writes_arrow_writers_bytes() {
        let rows = 10_000;
        let batch = RecordBatch::try_from_iter([
            (
                "channel",
                Arc::new(StringArray::from_iter_values(
                    (0..rows).map(|i| ["emg_rf", "emg_vm"][i / 5_000]),
                )) as _,
            ),
            (
                "sample_index",
                Arc::new(Int64Array::from_iter_values(0..rows as i64)) as _,
            ),
            (
                "value_v",
                Arc::new(Float64Array::from_iter_values(
                    (0..rows).map(|i| (i as f64 * 0.01).sin() * 1e-3),
                )) as _,
            ),
        ])
        .unwrap();
        let properties = || {
            WriterProperties::builder()
                .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap()))
                .set_max_row_group_row_count(Some(3_000))
                .set_column_encoding(ColumnPath::from("value_v"), Encoding::BYTE_STREAM_SPLIT)
                .set_column_dictionary_enabled(ColumnPath::from("value_v"), false)
                .build()
        };
        let mut reference =
            ArrowWriter::try_new(Vec::new(), batch.schema(), Some(properties())).unwrap();
        reference.write(&batch.slice(0, 4_000)).unwrap();
        reference.write(&batch.slice(4_000, 6_000)).unwrap();
        let reference = reference.into_inner().unwrap();
        // ArrowWriter cuts row groups across batches at 3 000 rows; the parallel writer cuts
        // each batch, so it is given the batch whole here, as write_parquet does.
        let mut whole =
            ArrowWriter::try_new(Vec::new(), batch.schema(), Some(properties())).unwrap();
        whole.write(&batch).unwrap();
        let whole = whole.into_inner().unwrap();
        assert_eq!(reference, whole, "ArrowWriter itself splits the same way");
        for threads in [1, 2, 4] {
            let parallel = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| encode_parallel(Vec::new(), std::slice::from_ref(&batch), properties()))
                .unwrap();
            assert_eq!(parallel, whole, "{threads} threads");
        }
    }
}
