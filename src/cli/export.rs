//! `emgpipe export`: outputs converted for other tools (MCAP for Foxglove, OpenSim storage).

use super::*;

/// Every `.parquet` file under `dir` (recursively), sorted.
pub(super) fn parquet_files(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                out.extend(parquet_files(&path));
            } else if path.extension().is_some_and(|e| e == "parquet") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// `subject=S01/trial=T01.parquet` → ("S01", "T01").
pub(super) fn partition_ids(path: &std::path::Path) -> (String, String) {
    let strip = |s: &str, prefix: &str| s.strip_prefix(prefix).unwrap_or(s).to_string();
    let trial = path
        .file_stem()
        .map(|s| strip(&s.to_string_lossy(), "trial="))
        .unwrap_or_default();
    let subject = path
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| strip(&s.to_string_lossy(), "subject="))
        .unwrap_or_default();
    (subject, trial)
}

pub(super) fn export_command(dataset: &DatasetArgs, out: Option<PathBuf>) -> Result<ExitCode> {
    use emgpipe_io::columns::TableColumns;
    use emgpipe_io::export::{storage_text, table_to_mcap};
    let (manifest, root) = stage_inputs("export", dataset, out)?;
    let export = root.join("export");
    let read = |path: &std::path::Path| TableColumns::read(path).map_err(anyhow::Error::msg);
    let write = |path: PathBuf, bytes: &[u8]| -> Result<()> {
        emgpipe_io::parquet_io::write_bytes_atomic(&path, bytes).map_err(anyhow::Error::msg)
    };
    let metadata = |table: &str, source: &std::path::Path| {
        std::collections::BTreeMap::from([
            ("dataset".to_string(), manifest.dataset.name.clone()),
            ("table".to_string(), table.to_string()),
            ("source".to_string(), source.display().to_string()),
            (
                "emgpipe_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
        ])
    };
    // One table file as one MCAP file: a topic, its schema's name, the table's name.
    let to_mcap =
        |path: &std::path::Path, target: PathBuf, topic: &str, schema: &str, table: &str| {
            let bytes = table_to_mcap(
                read(path)?.batch(),
                "time_s",
                topic,
                schema,
                metadata(table, path),
            )
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            write(target, &bytes)
        };
    let mut storage = 0;
    let conditioned = parquet_files(&root.join("condition/conditioned"));
    for path in &conditioned {
        let (subject, trial) = partition_ids(path);
        to_mcap(
            path,
            export.join(format!("mcap/conditioned/{subject}/{trial}.mcap")),
            "/emgpipe/conditioned",
            "emgpipe.Conditioned",
            "conditioned",
        )?;
    }
    let replayed = parquet_files(&root.join("replay/series"));
    for path in &replayed {
        let run = path
            .file_stem()
            .map(|s| s.to_string_lossy().trim_start_matches("run=").to_string())
            .unwrap_or_default();
        to_mcap(
            path,
            export.join(format!("mcap/replay/{run}.mcap")),
            "/emgpipe/replay",
            "emgpipe.ReplaySeries",
            "replay_series",
        )?;
    }
    // The dataset's own moment column and sign, so the file overlays its inverse dynamics.
    let (label, sign) = manifest
        .opensim
        .as_ref()
        .and_then(|o| {
            o.knee_moment_column
                .clone()
                .map(|c| (c, o.knee_moment_sign))
        })
        .unwrap_or_else(|| ("knee_flexion_moment".to_string(), 1.0));
    for path in parquet_files(&root.join("validate/series")) {
        let (subject, trial) = partition_ids(&path);
        let table = read(&path)?;
        let column = |name: &str| -> Result<Vec<f64>> {
            Ok(table
                .f64(name)
                .map_err(anyhow::Error::msg)?
                .into_iter()
                .map(|v| v / sign)
                .collect())
        };
        let time = table.f64("time_s").map_err(anyhow::Error::msg)?;
        let text = storage_text(
            &format!("emgpipe calibrated knee moment ({subject} {trial})"),
            &time,
            &[
                (label.clone(), column("model_torque_nm")?),
                (format!("{label}_measured"), column("measured_torque_nm")?),
                (
                    format!("{label}_nominal_model"),
                    column("nominal_model_torque_nm")?,
                ),
                (
                    format!("{label}_linear_baseline"),
                    column("baseline_torque_nm")?,
                ),
            ],
        );
        write(
            export.join(format!("sto/{subject}/{trial}_knee_moment.sto")),
            text.as_bytes(),
        )?;
        storage += 1;
    }
    let (conditioned, replayed) = (conditioned.len(), replayed.len());
    if conditioned + replayed + storage == 0 {
        anyhow::bail!(
            "export: nothing to export under {} (no condition/conditioned, replay/series or validate/series): run `emgpipe run --dataset {} --out {}` first",
            root.display(),
            dataset.dataset.display(),
            root.display()
        );
    }
    say!(
        "export: {conditioned} conditioned trials and {replayed} replayed runs as MCAP, {storage} held-out trials as OpenSim storage\n  files: {}",
        export.display()
    );
    Ok(ExitCode::SUCCESS)
}
