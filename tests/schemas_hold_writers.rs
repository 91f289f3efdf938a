//! Every Parquet file the binary writes matches the schema file of its table, column for
//! column, and carries provenance.

mod common;
use common::*;

#[test]
fn every_written_table_matches_its_schema_file_and_has_provenance() {
    let (_guard, cohort, out, _) = simulated_cohort(7, "run");
    let mut files = files_with_extension(&cohort, "parquet");
    files.extend(files_with_extension(&out, "parquet"));
    // OpenSim envelopes (raw_envelope) and an external knee moment: the CEINMS-RT excerpt.
    let opensim = tempfile::tempdir().unwrap();
    let opensim_out = opensim.path().to_str().unwrap();
    run_ok(&[
        "run",
        "--dataset",
        "tests/fixtures/ceinmsrt-excerpt.toml",
        "--out",
        opensim_out,
        // The tables are what this test is about; the 4 s excerpt's model does not beat the
        // linear baseline, which would otherwise exit 2.
        "--accept-poor-fits",
    ]);
    files.extend(files_with_extension(opensim.path(), "parquet"));
    let mut tables_seen = std::collections::BTreeSet::new();
    for path in &files {
        let metadata: std::collections::HashMap<_, _> = emgpipe_io::read_parquet_metadata(path)
            .unwrap()
            .into_iter()
            .collect();
        let table = metadata
            .get("emgpipe.table")
            .filter(|t| !t.is_empty())
            .unwrap_or_else(|| panic!("{} names no table", path.display()));
        for key in [
            "emgpipe.version",
            "emgpipe.config",
            "emgpipe.inputs",
            "emgpipe.stage",
        ] {
            assert!(metadata.contains_key(key), "{} lacks {key}", path.display());
        }
        // Per-trial tables name the files they were computed from, with their hashes.
        if [
            "raw_emg",
            "raw_encoder",
            "raw_envelope",
            "raw_geometry",
            "conditioned",
            "ground_truth_signals",
            "calibration_parameters",
            "validation_series",
            "validation_metrics",
        ]
        .contains(&table.as_str())
        {
            let inputs: Vec<serde_json::Value> =
                serde_json::from_str(&metadata["emgpipe.inputs"]).unwrap();
            assert!(!inputs.is_empty(), "{} lists no inputs", path.display());
            assert!(inputs
                .iter()
                .all(|i| i["sha256"].as_str().is_some_and(|h| h.len() == 64)));
            if table == "validation_series" {
                // The calibrated parameters and this trial's own conditioned table, no others.
                let trial = path
                    .file_stem()
                    .unwrap()
                    .to_string_lossy()
                    .replace("trial=", "");
                assert_eq!(inputs.len(), 2, "{}", path.display());
                assert!(inputs.iter().any(|i| i["path"]
                    .as_str()
                    .is_some_and(|p| p.ends_with(&format!("trial={trial}.parquet")))));
            }
        }
        let batch = read_one(path);
        let actual = batch.schema();
        // A repeated field (raw_emg's one column per channel) is expanded with the items
        // this file's columns name; every other table is its schema file as it stands.
        let columns: Vec<&str> = actual.fields().iter().map(|f| f.name().as_str()).collect();
        let expected = emgpipe_io::table_schema(table).expected_for(&columns);
        if table == "raw_emg" {
            assert!(
                actual.fields().len() > 4,
                "{}: no channel column",
                path.display()
            );
            for field in actual.fields().iter().skip(4) {
                assert!(
                    field.metadata().contains_key("emgpipe.channel"),
                    "{}: {} names no channel",
                    path.display(),
                    field.name()
                );
            }
        }
        assert_eq!(
            actual.fields().len(),
            expected.fields().len(),
            "{}",
            path.display()
        );
        for (a, e) in actual.fields().iter().zip(expected.fields()) {
            assert_eq!(
                (a.name(), a.data_type(), a.is_nullable()),
                (e.name(), e.data_type(), e.is_nullable()),
                "{}: column differs from schemas/{table}.json",
                path.display()
            );
        }
        tables_seen.insert(table.clone());
    }
    // Every schema file is exercised by some writer.
    for (name, _) in emgpipe_io::schema::SCHEMA_FILES {
        assert!(
            tables_seen.contains(*name),
            "no output of table {name} was checked"
        );
    }
}
