//! The README's main job on the bundled sample: ingest → condition → calibrate → validate →
//! report, and a report whose every validation trial has its figure, whose SVGs carry the
//! plotted series, and whose links resolve.

mod common;
use common::*;

use std::collections::BTreeSet;

#[test]
fn run_on_the_sample_writes_a_complete_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sample");
    let stdout = run_sample(&out);
    // Every trial of both subjects ingested.
    assert_eq!(stdout.matches("ingest 42 trials").count(), 2, "{stdout}");
    for table in ["raw_emg", "raw_encoder"] {
        let files = files_with_extension(&out.join("ingest").join(table), "parquet");
        assert_eq!(files.len(), 84, "{table}");
    }
    let index = out.join("report/index.html");
    assert!(
        stdout.contains(&format!("open: {}", index.display())),
        "the summary must say where the report is:\n{stdout}"
    );
    assert_eq!(
        stdout.matches("validate NRMSE").count(),
        2,
        "one validation line per subject:\n{stdout}"
    );
    assert_eq!(stdout.matches("over 20 trials").count(), 2, "{stdout}");

    let manifest =
        emgpipe_io::Manifest::from_path("datasets/sample/manifest.toml".as_ref()).unwrap();
    let metrics = read_one(&out.join("validate/validation_metrics.parquet"));
    let nrmse = f64_column(&metrics, "nrmse");
    assert_eq!(nrmse.len(), 40);
    assert!(nrmse.iter().all(|v| v.is_finite() && *v > 0.0));

    let report = out.join("report");
    let mut pages = BTreeSet::new();
    for subject in &manifest.subjects {
        let page = std::fs::read_to_string(report.join(format!("{}.html", subject.id))).unwrap();
        for trial in manifest
            .trials
            .iter()
            .filter(|t| t.subject == subject.id && t.role == "validation")
        {
            let anchor = format!("<figure id=\"trial-{}\"", trial.id);
            let start = page.find(&anchor).unwrap_or_else(|| {
                panic!(
                    "{}: no figure for validation trial {}",
                    subject.id, trial.id
                )
            });
            let figure = &page[start..start + page[start..].find("</figure>").unwrap()];
            // The figure is an SVG with the torque, angle and EMG series drawn as lines and
            // named in its legend.
            assert!(figure.contains("<svg"), "{}", trial.id);
            for label in ["measured τ", "calibrated model τ (Eq. 9)", "knee angle"] {
                assert!(figure.contains(label), "{} lacks {label}", trial.id);
            }
            let muscles = if trial.task == "flexion" {
                ["biceps_femoris", "semimembranosus", "semitendinosus"]
            } else {
                ["rectus_femoris", "vastus_medialis", "vastus_lateralis"]
            };
            for m in muscles {
                assert!(figure.contains(m), "{} lacks the {m} envelope", trial.id);
            }
            // 3 torques + angle + 3 envelopes, each a polyline with many points.
            let lines: Vec<&str> = figure.split("<polyline").skip(1).collect();
            assert!(lines.len() >= 7, "{}: {} polylines", trial.id, lines.len());
            let longest = lines.iter().map(|l| l.split(' ').count()).max().unwrap();
            assert!(longest > 200, "{}: the series were not drawn", trial.id);
        }
        // The page leads with the answer: the verdict, then the held-out torques, then the
        // calibration.
        let at = |needle: &str| page.find(needle).unwrap_or_else(|| panic!("no {needle}"));
        assert!(
            page.contains("data-verdict=\"beats_both\""),
            "{}",
            subject.id
        );
        assert!(at("id=\"verdict\"") < at("<figure id=\"trial-"));
        assert!(at("<figure id=\"trial-") < at("<h2>Calibration"));
        // Calibration section: convergence plot and parameter table.
        assert!(page.contains("id=\"convergence\""));
        assert!(page.contains("<h3>Identifiability</h3>"));
        pages.insert(format!("{}.html", subject.id));
        check_links(&report, &page);
    }
    let index_page = std::fs::read_to_string(&index).unwrap();
    assert!(index_page.contains("id=\"nrmse-distribution\""));
    check_links(&report, &index_page);
    for page in &pages {
        assert!(
            index_page.contains(&format!("href=\"{page}\"")),
            "index does not link {page}"
        );
    }
    let summary = std::fs::read_to_string(report.join("summary.md")).unwrap();
    assert_contains(&summary, "| cohort | all | all | 40 |");

    // The analysis page: linked from the index and the replay page, its figures drawn, the
    // paper's claims next to what the analysis found.
    let analysis = std::fs::read_to_string(report.join("analysis.html")).unwrap();
    assert!(index_page.contains("href=\"analysis.html\""));
    let replay = std::fs::read_to_string(report.join("replay.html")).unwrap();
    assert!(replay.contains("href=\"analysis.html\""));
    check_links(&report, &analysis);
    check_links(&report, &replay);
    // Bode, poles, and for each drawn reading a μ figure and a map.
    assert_eq!(analysis.matches("<svg").count(), 6, "analysis.html figures");
    for needle in [
        "paper 000 Fig. 11",
        "paper 000 Fig. 12",
        "Eq. 24–36",
        "simulation_1",
        "complex_repeated",
        "published design",
    ] {
        assert!(analysis.contains(needle), "analysis.html lacks {needle}");
    }
}

/// Every `href` points at an existing file in the report folder or an id on the page.
fn check_links(report: &std::path::Path, page: &str) {
    for href in page
        .split("href=\"")
        .skip(1)
        .map(|s| &s[..s.find('"').unwrap()])
    {
        if let Some(id) = href.strip_prefix('#') {
            assert!(
                page.contains(&format!("id=\"{id}\"")),
                "dangling anchor #{id}"
            );
        } else {
            assert!(report.join(href).exists(), "dangling link {href}");
        }
    }
}
