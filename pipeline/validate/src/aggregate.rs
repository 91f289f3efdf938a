//! Cohort aggregates of the per-trial metrics as polars lazy queries over the
//! `validation_metrics` Parquet output, so the same queries serve two subjects or hundreds.
//!
//! The file is read with arrow-rs (the project's Parquet reader) and handed to polars as a
//! frame, not scanned by polars itself: polars 0.46 (the last release whose `lazy` + `parquet`
//! features do not pull in an HTTP/cloud stack) rejects the footer that arrow-rs 60 writes
//! ("Invalid thrift: bad data", for every file, whatever the writer options: measured). The
//! metrics table has one row per trial, so reading it whole costs nothing even for a cohort of
//! hundreds of subjects; the per-sample tables are never loaded for aggregation.

use std::path::Path;

use emgpipe_io::columns::TableColumns;
use polars::prelude::*;

/// One row of `validation_summary`.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    /// What the row aggregates over: `subject_task`, `subject`, `task` or `cohort`.
    pub level: &'static str,
    /// The subject, on `subject_task` and `subject` rows.
    pub subject_id: Option<String>,
    /// The task, on `subject_task` and `task` rows.
    pub task: Option<String>,
    /// Held-out trials aggregated.
    pub trials: i64,
    /// Mean NRMSE (Eq. 14) of the calibrated model, as a fraction.
    pub nrmse_mean: f64,
    /// Its sample standard deviation (`None` for a single trial).
    pub nrmse_sd: Option<f64>,
    /// Median NRMSE.
    pub nrmse_median: f64,
    /// Smallest NRMSE.
    pub nrmse_min: f64,
    /// Largest NRMSE.
    pub nrmse_max: f64,
    /// Mean RMSE [N·m].
    pub rmse_mean_nm: f64,
    /// Mean coefficient of determination R².
    pub r_squared_mean: f64,
    /// Mean NRMSE of the nominal (uncalibrated) model.
    pub nominal_nrmse_mean: f64,
    /// Mean NRMSE of the linear regression baseline on the same trials.
    pub baseline_nrmse_mean: f64,
    /// Mean Pearson correlation of the calibrated model with the measured torque.
    pub correlation_mean: f64,
    /// Whether the calibrated model is a usable result ([`Verdict::judge`]).
    pub verdict: Verdict,
}

/// The least mean held-out correlation of a usable model with the measured torque. Below it
/// the model does not follow the torque's shape, whatever its NRMSE (a model whose
/// correlation is −0.18 can still score a finite NRMSE on a trial with a small range).
pub const MIN_CORRELATION: f64 = 0.5;

/// Whether a calibrated model is a usable result on its held-out trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Lower mean NRMSE than the linear baseline and the nominal model, and a mean correlation
    /// of at least [`MIN_CORRELATION`].
    BeatsBoth,
    /// Its mean NRMSE is not below the linear baseline's: the physiology adds nothing a
    /// regression on the envelopes does not already do.
    LosesToBaseline,
    /// Its mean NRMSE is not below the nominal model's: calibration made it worse.
    LosesToNominal,
    /// Its mean correlation with the measured torque is below [`MIN_CORRELATION`].
    Uncorrelated,
}

impl Verdict {
    /// The verdict of mean NRMSEs (calibrated, baseline, nominal) and mean correlation; the
    /// first failing rule names it (baseline, nominal, correlation). A comparison with a peer
    /// that has no value (NaN) is not made.
    pub fn judge(nrmse: f64, baseline: f64, nominal: f64, correlation: f64) -> Verdict {
        // `nrmse` is finite where this is called (checked first).
        let loses = |peer: f64| peer.is_finite() && nrmse >= peer;
        if !nrmse.is_finite() || loses(baseline) {
            Verdict::LosesToBaseline
        } else if loses(nominal) {
            Verdict::LosesToNominal
        } else if correlation.is_nan() || correlation < MIN_CORRELATION {
            Verdict::Uncorrelated
        } else {
            Verdict::BeatsBoth
        }
    }

    /// The name in `validation_summary.verdict`.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::BeatsBoth => "beats_both",
            Verdict::LosesToBaseline => "loses_to_baseline",
            Verdict::LosesToNominal => "loses_to_nominal",
            Verdict::Uncorrelated => "uncorrelated",
        }
    }

    /// Whether the model is usable.
    pub fn usable(self) -> bool {
        self == Verdict::BeatsBoth
    }
}

fn aggregates() -> Vec<Expr> {
    vec![
        len().cast(DataType::Int64).alias("trials"),
        col("nrmse").mean().alias("nrmse_mean"),
        col("nrmse").std(1).alias("nrmse_sd"),
        col("nrmse").median().alias("nrmse_median"),
        col("nrmse").min().alias("nrmse_min"),
        col("nrmse").max().alias("nrmse_max"),
        col("rmse_nm").mean().alias("rmse_mean_nm"),
        col("r_squared").mean().alias("r_squared_mean"),
        col("nominal_nrmse").mean().alias("nominal_nrmse_mean"),
        col("baseline_nrmse").mean().alias("baseline_nrmse_mean"),
        col("correlation").mean().alias("correlation_mean"),
    ]
}

fn rows(
    frame: DataFrame,
    level: &'static str,
    by_subject: bool,
    by_task: bool,
) -> PolarsResult<Vec<SummaryRow>> {
    let text = |name: &str| -> PolarsResult<Vec<Option<String>>> {
        Ok(frame
            .column(name)?
            .str()?
            .into_iter()
            .map(|v| v.map(str::to_string))
            .collect())
    };
    let float = |name: &str| -> PolarsResult<Vec<Option<f64>>> {
        Ok(frame.column(name)?.f64()?.into_iter().collect())
    };
    let n = frame.height();
    let subjects = if by_subject {
        text("subject_id")?
    } else {
        vec![None; n]
    };
    let tasks = if by_task {
        text("task")?
    } else {
        vec![None; n]
    };
    let trials: Vec<Option<i64>> = frame.column("trials")?.i64()?.into_iter().collect();
    let (mean, sd, median, min, max, rmse, r2, nominal) = (
        float("nrmse_mean")?,
        float("nrmse_sd")?,
        float("nrmse_median")?,
        float("nrmse_min")?,
        float("nrmse_max")?,
        float("rmse_mean_nm")?,
        float("r_squared_mean")?,
        float("nominal_nrmse_mean")?,
    );
    let baseline = float("baseline_nrmse_mean")?;
    let correlation = float("correlation_mean")?;
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    Ok((0..n)
        .map(|i| SummaryRow {
            level,
            subject_id: subjects[i].clone(),
            task: tasks[i].clone(),
            trials: trials[i].unwrap_or(0),
            nrmse_mean: nan(mean[i]),
            nrmse_sd: sd[i].filter(|v| v.is_finite()),
            nrmse_median: nan(median[i]),
            nrmse_min: nan(min[i]),
            nrmse_max: nan(max[i]),
            rmse_mean_nm: nan(rmse[i]),
            r_squared_mean: nan(r2[i]),
            nominal_nrmse_mean: nan(nominal[i]),
            baseline_nrmse_mean: nan(baseline[i]),
            correlation_mean: nan(correlation[i]),
            verdict: Verdict::judge(
                nan(mean[i]),
                nan(baseline[i]),
                nan(nominal[i]),
                nan(correlation[i]),
            ),
        })
        .collect())
}

/// The columns the aggregates need, as a polars frame.
fn metrics_frame(metrics_path: &Path) -> PolarsResult<DataFrame> {
    let fail = |e: String| PolarsError::ComputeError(e.into());
    let table = TableColumns::read(metrics_path).map_err(fail)?;
    let text = |name: &str| -> PolarsResult<Column> {
        Ok(Column::new(
            name.into(),
            table.opt_text(name).map_err(fail)?,
        ))
    };
    let float = |name: &str| -> PolarsResult<Column> {
        Ok(Column::new(name.into(), table.f64(name).map_err(fail)?))
    };
    DataFrame::new(vec![
        text("subject_id")?,
        text("task")?,
        float("nrmse")?,
        float("rmse_nm")?,
        float("r_squared")?,
        float("nominal_nrmse")?,
        float("baseline_nrmse")?,
        float("correlation")?,
    ])
}

/// Subject × task, subject, task and cohort aggregates of `validation_metrics.parquet`.
pub fn summarize(metrics_path: &Path) -> PolarsResult<Vec<SummaryRow>> {
    let frame = metrics_frame(metrics_path)?;
    let query = || -> PolarsResult<LazyFrame> { Ok(frame.clone().lazy()) };
    let grouped = |keys: &[&str]| -> PolarsResult<DataFrame> {
        let by: Vec<Expr> = keys.iter().map(|k| col(*k)).collect();
        query()?
            .group_by(by)
            .agg(aggregates())
            .sort(keys.to_vec(), SortMultipleOptions::default())
            .collect()
    };
    let mut out = rows(
        grouped(&["subject_id", "task"])?,
        "subject_task",
        true,
        true,
    )?;
    out.extend(rows(grouped(&["subject_id"])?, "subject", true, false)?);
    out.extend(rows(grouped(&["task"])?, "task", false, true)?);
    let cohort = query()?.select(aggregates()).collect()?;
    out.extend(rows(cohort, "cohort", false, false)?);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_names_the_first_rule_a_model_fails() {
        // The sample's S01: 6.5 % against 31.9 % and 22.1 %, correlation 0.99.
        assert_eq!(
            Verdict::judge(0.065, 0.319, 0.221, 0.99),
            Verdict::BeatsBoth
        );
        // A 52 % model against a 17 % regression, correlation −0.18: the baseline rule first.
        assert_eq!(
            Verdict::judge(0.521, 0.173, 0.60, -0.18),
            Verdict::LosesToBaseline
        );
        // A tie is no win.
        assert_eq!(Verdict::judge(0.2, 0.2, 0.5, 0.9), Verdict::LosesToBaseline);
        assert_eq!(Verdict::judge(0.2, 0.3, 0.15, 0.9), Verdict::LosesToNominal);
        assert_eq!(Verdict::judge(0.2, 0.3, 0.4, 0.49), Verdict::Uncorrelated);
        assert_eq!(
            Verdict::judge(0.2, 0.3, 0.4, f64::NAN),
            Verdict::Uncorrelated
        );
        // A peer without a value is not compared; a model without one is not usable.
        assert_eq!(Verdict::judge(0.2, f64::NAN, 0.4, 0.9), Verdict::BeatsBoth);
        assert_eq!(
            Verdict::judge(f64::NAN, 0.3, 0.4, 0.9),
            Verdict::LosesToBaseline
        );
        assert!(Verdict::BeatsBoth.usable() && !Verdict::Uncorrelated.usable());
    }
}
