//! Validation shared by the readers: clocks (monotonic, no duplicates, rate as declared, gaps),
//! finiteness and clipping. Each check names where it failed through a `locate` callback, so a
//! text reader can say "line 5690" and an MCAP reader "message 12 (log time …)".

/// What a clock looked like.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClockReport {
    /// Rate from the median sample step.
    pub measured_rate_hz: f64,
    /// Runs of missing samples.
    pub gaps: usize,
    /// Total duration of the gaps [s].
    pub gap_duration_s: f64,
    /// Start time and duration of the longest gap.
    pub longest_gap: Option<(f64, f64)>,
    /// From the first to the last sample [s].
    pub duration_s: f64,
}

impl ClockReport {
    /// A warning naming `what`'s gaps and the longest, or `None` without gaps.
    pub fn describe_gaps(&self, what: &str) -> Option<String> {
        let (at, longest) = self.longest_gap?;
        Some(format!(
            "{what}: {} gap{} ({:.3} s missing in all, longest {longest:.3} s after t = {at:.3} s)",
            self.gaps,
            if self.gaps == 1 { "" } else { "s" },
            self.gap_duration_s
        ))
    }
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

/// Checks a time column [s] against the manifest's rate and returns each sample's index on that
/// rate's grid (from 0; a gap leaves a jump). `tolerance` is the largest relative difference
/// between the measured (median-step) and declared rate.
pub fn check_clock(
    time_s: &[f64],
    rate_hz: f64,
    tolerance: f64,
    what: &str,
    locate: &dyn Fn(usize) -> String,
) -> Result<(Vec<i64>, ClockReport), String> {
    check_increasing(time_s, what, locate)?;
    let mut report = ClockReport {
        duration_s: time_s[time_s.len() - 1] - time_s[0],
        ..ClockReport::default()
    };
    if time_s.len() >= 2 {
        let steps: Vec<f64> = time_s.windows(2).map(|w| w[1] - w[0]).collect();
        report.measured_rate_hz = 1.0 / median(steps);
        let off = (report.measured_rate_hz - rate_hz).abs() / rate_hz;
        if off > tolerance {
            return Err(format!(
                "{what}: measured rate {:.4} Hz (median step) is {:.2} % off the manifest's {rate_hz} Hz (tolerance {:.2} %)",
                report.measured_rate_hz,
                100.0 * off,
                100.0 * tolerance
            ));
        }
    } else {
        report.measured_rate_hz = rate_hz;
    }
    let t0 = time_s[0];
    let mut index = Vec::with_capacity(time_s.len());
    for (k, &t) in time_s.iter().enumerate() {
        let i = ((t - t0) * rate_hz).round() as i64;
        if let Some(&prev) = index.last() {
            if i == prev {
                return Err(format!(
                    "{what}: samples less than half a period apart at {} (t = {t} s): jitter beyond the {rate_hz} Hz grid",
                    locate(k)
                ));
            }
            if i > prev + 1 {
                let missing = (i - prev - 1) as f64 / rate_hz;
                report.gaps += 1;
                report.gap_duration_s += missing;
                if report.longest_gap.is_none_or(|(_, d)| missing > d) {
                    report.longest_gap = Some((time_s[k - 1] - t0, missing));
                }
            }
        }
        index.push(i);
    }
    Ok((index, report))
}

/// A time column that is non-empty, finite and strictly increasing; else an error naming the
/// first sample that is not (time going back, a duplicate).
pub fn check_increasing(
    time_s: &[f64],
    what: &str,
    locate: &dyn Fn(usize) -> String,
) -> Result<(), String> {
    if time_s.is_empty() {
        return Err(format!("{what}: no samples"));
    }
    if let Some(k) = time_s.iter().position(|t| !t.is_finite()) {
        return Err(format!("{what}: time is {} at {}", time_s[k], locate(k)));
    }
    for k in 1..time_s.len() {
        let (prev, t) = (time_s[k - 1], time_s[k]);
        if t < prev {
            return Err(format!(
                "{what}: time goes back from {prev} s to {t} s at {} (not monotonic)",
                locate(k)
            ));
        }
        if t == prev {
            return Err(format!(
                "{what}: duplicate timestamp {t} s at {} and the sample before",
                locate(k)
            ));
        }
    }
    Ok(())
}

/// How a file's own clock was read ([`file_clock`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FileClock {
    /// The clock's rate [Hz]: the declared one when the file is on it, else the file's own.
    pub rate_hz: f64,
    /// Each sample's number on that grid from the file's first sample (gaps leave jumps).
    pub sample_index: Vec<i64>,
    /// The sample times [s], the file's own; for a file that was not on one grid, the uniform
    /// grid the values are interpolated onto (`resampled_from`).
    pub time_s: Vec<f64>,
    /// For a file whose samples were not on one uniform grid: its own times, which the values
    /// are linearly interpolated from onto `time_s`.
    pub resampled_from: Option<Vec<f64>>,
    /// Gaps and duration.
    pub report: ClockReport,
}

impl FileClock {
    /// `values` (one per file sample) on this clock: the values themselves, or their linear
    /// interpolation onto the uniform grid for a file that was resampled.
    pub fn values(&self, values: &[f64]) -> Vec<f64> {
        match &self.resampled_from {
            None => values.to_vec(),
            Some(source) => interpolate(source, values, &self.time_s),
        }
    }
}

/// Linear interpolation of (`times`, `values`) at `at` (inside `times`' span; the ends are held).
pub fn interpolate(times: &[f64], values: &[f64], at: &[f64]) -> Vec<f64> {
    let mut j = 0;
    at.iter()
        .map(|&t| {
            while j + 2 < times.len() && times[j + 1] <= t {
                j += 1;
            }
            if times.len() < 2 || t <= times[0] {
                return values[0];
            }
            if t >= times[times.len() - 1] {
                return values[values.len() - 1];
            }
            let w = (t - times[j]) / (times[j + 1] - times[j]);
            values[j] + w * (values[j + 1] - values[j])
        })
        .collect()
}

/// A storage file's clock from its own time column.
///
/// - The rate is the file's own (its median step), so files of one dataset may run at
///   different rates (a resampled gait cycle of 101 frames runs at its own rate). A declared
///   rate is a check: the file must be on it within `tolerance` ("the same clock"), and is then
///   read at exactly that rate.
/// - Samples on one uniform grid (every time within a quarter period of `t0 + i / rate`) keep
///   their values; a missing row is a gap (a jump in the sample numbers), reported, never
///   filled here.
/// - A file whose times are not on one grid (jitter, a non-uniform export) is put on the
///   uniform grid of its mean rate over its span by linear interpolation, with a warning; its
///   values are read through [`FileClock::values`].
/// - Time going back, duplicate or non-finite times are errors with their line.
pub fn file_clock(
    time_s: &[f64],
    declared_hz: Option<f64>,
    tolerance: f64,
    what: &str,
    locate: &dyn Fn(usize) -> String,
) -> Result<(FileClock, Option<String>), String> {
    check_increasing(time_s, what, locate)?;
    if time_s.len() < 2 {
        return Err(format!(
            "{what}: one sample at {}; a clock needs two",
            locate(0)
        ));
    }
    let t0 = time_s[0];
    let span = time_s[time_s.len() - 1] - t0;
    let own_hz = 1.0 / median(time_s.windows(2).map(|w| w[1] - w[0]).collect());
    let off = |rate: f64, declared: f64| (rate - declared).abs() / declared;
    if let Some(declared) = declared_hz {
        if off(own_hz, declared) > tolerance {
            return Err(format!(
                "{what}: the file's own rate {own_hz:.4} Hz (median step of its time column) is {:.2} % off the declared {declared} Hz (tolerance {:.2} %): not the same clock",
                100.0 * off(own_hz, declared),
                100.0 * tolerance
            ));
        }
    }
    let mean_hz = (time_s.len() - 1) as f64 / span;
    let on_grid = |rate: f64| {
        time_s.iter().all(|t| {
            let i = (t - t0) * rate;
            (i - i.round()).abs() <= 0.25
        })
    };
    // A declared rate is the clock; a file's own is its mean rate when every sample is on that
    // grid (the precise estimate), else its median step's (a grid with gaps).
    let candidates = match declared_hz {
        Some(declared) => vec![declared],
        None => vec![mean_hz, own_hz],
    };
    if let Some(rate) = candidates.into_iter().find(|r| on_grid(*r)) {
        let (sample_index, report) = check_clock(time_s, rate, f64::INFINITY, what, locate)?;
        let rate = declared_hz
            .unwrap_or_else(|| crate::trial::Clock::rate_of(&sample_index, time_s).unwrap_or(rate));
        return Ok((
            FileClock {
                rate_hz: rate,
                sample_index,
                time_s: time_s.to_vec(),
                resampled_from: None,
                report,
            },
            None,
        ));
    }
    // Not on one grid: the uniform grid of the mean rate over the span.
    let rate = match declared_hz {
        Some(declared) if off(mean_hz, declared) <= tolerance => declared,
        Some(declared) => {
            return Err(format!(
                "{what}: not on one uniform grid, and its mean rate {mean_hz:.4} Hz is {:.2} % off the declared {declared} Hz",
                100.0 * off(mean_hz, declared)
            ))
        }
        None => mean_hz,
    };
    let n = (span * rate + 1e-9).floor() as usize + 1;
    let grid: Vec<f64> = (0..n).map(|k| t0 + k as f64 / rate).collect();
    let worst = time_s
        .iter()
        .enumerate()
        .map(|(k, t)| (k, ((t - t0) * rate - ((t - t0) * rate).round()).abs()))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, d)| format!("{:.2} of a period at {}", d, locate(k)))
        .unwrap_or_default();
    let warning = format!(
        "{what}: samples are not on one uniform grid (worst {worst}); linearly interpolated onto {n} samples at {rate:.4} Hz"
    );
    Ok((
        FileClock {
            rate_hz: rate,
            sample_index: (0..n as i64).collect(),
            time_s: grid,
            resampled_from: Some(time_s.to_vec()),
            report: ClockReport {
                measured_rate_hz: mean_hz,
                duration_s: span,
                ..ClockReport::default()
            },
        },
        Some(warning),
    ))
}

/// Gaps of a clock whose sample indices are already known (MCAP batches carry their own counts).
pub fn gaps_in_index(clock: &crate::trial::Clock) -> ClockReport {
    let (sample_index, time_s, rate_hz) = (&clock.sample_index, &clock.time_s, clock.rate_hz);
    let mut report = ClockReport {
        measured_rate_hz: rate_hz,
        duration_s: match (time_s.first(), time_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        },
        ..ClockReport::default()
    };
    for k in 1..sample_index.len() {
        let jump = sample_index[k] - sample_index[k - 1];
        if jump > 1 {
            let missing = (jump - 1) as f64 / rate_hz;
            report.gaps += 1;
            report.gap_duration_s += missing;
            if report.longest_gap.is_none_or(|(_, d)| missing > d) {
                report.longest_gap = Some((time_s[k - 1] - time_s[0], missing));
            }
        }
    }
    report
}

/// The first sample that is NaN or infinite, as an error naming the channel and its place.
pub fn require_finite(
    values: &[f64],
    channel: &str,
    locate: &dyn Fn(usize) -> String,
) -> Result<(), String> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(format!("channel {channel}: {} at {}", values[k], locate(k))),
        None => Ok(()),
    }
}

/// Samples at the ADC rails (`low`, `high` in volts: a two's-complement ADC of b bits reads
/// −2^(b−1) … 2^(b−1)−1 counts), as a warning naming the channel, the count and the first time.
/// Clipped EMG is kept (it still carries timing) but its amplitude there is wrong.
pub fn clipping_warning(
    values: &[f64],
    (low, high): (f64, f64),
    channel: &str,
    time_s: &[f64],
) -> Option<String> {
    let slack = 1e-9 * low.abs().max(high.abs());
    let mut count = 0usize;
    let mut first = None;
    for (k, v) in values.iter().enumerate() {
        if *v <= low + slack || *v >= high - slack {
            count += 1;
            first.get_or_insert(k);
        }
    }
    first.map(|k| {
        format!(
            "channel {channel}: {count} samples ({:.2} %) at the ADC rails ({low} V, {high} V), first at t = {:.4} s",
            100.0 * count as f64 / values.len() as f64,
            time_s[k]
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(k: usize) -> String {
        format!("row {k}")
    }

    #[test]
    fn a_clean_clock_has_no_gaps_and_its_rate() {
        let t: Vec<f64> = (0..101).map(|k| k as f64 * 0.01).collect();
        let (index, report) = check_clock(&t, 100.0, 0.01, "envelopes", &at).unwrap();
        assert_eq!(index, (0..101).collect::<Vec<i64>>());
        assert!((report.measured_rate_hz - 100.0).abs() < 1e-9);
        assert_eq!(report.gaps, 0);
        assert!((report.duration_s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gaps_are_counted_and_measured() {
        let mut t: Vec<f64> = (0..10).map(|k| k as f64 * 0.01).collect();
        t.extend((13..20).map(|k| k as f64 * 0.01));
        t.extend((25..30).map(|k| k as f64 * 0.01));
        let (index, report) = check_clock(&t, 100.0, 0.01, "x", &at).unwrap();
        assert_eq!(index[10], 13);
        assert_eq!(report.gaps, 2);
        assert!((report.gap_duration_s - 0.08).abs() < 1e-12);
        let (start, longest) = report.longest_gap.unwrap();
        assert!((start - 0.19).abs() < 1e-12 && (longest - 0.05).abs() < 1e-12);
        assert!(report.describe_gaps("x").unwrap().contains("2 gaps"));
    }

    #[test]
    fn clock_errors_name_the_place() {
        let e = check_clock(&[0.0, 0.01, 0.005], 100.0, 0.01, "ik", &at).unwrap_err();
        assert!(e.contains("goes back") && e.contains("row 2"), "{e}");
        let e = check_clock(&[0.0, 0.01, 0.01], 100.0, 0.01, "ik", &at).unwrap_err();
        assert!(e.contains("duplicate timestamp 0.01 s at row 2"), "{e}");
        let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.0105).collect();
        let e = check_clock(&t, 100.0, 0.01, "ik", &at).unwrap_err();
        assert!(e.contains("4.76 % off the manifest's 100 Hz"), "{e}");
        let e = check_clock(&[0.0, f64::NAN], 100.0, 0.01, "ik", &at).unwrap_err();
        assert!(e.contains("time is NaN at row 1"), "{e}");
        let e = check_clock(&[0.0, 0.01, 0.014, 0.02, 0.03], 100.0, 0.5, "ik", &at).unwrap_err();
        assert!(e.contains("less than half a period"), "{e}");
    }

    #[test]
    fn finiteness_and_clipping() {
        let e = require_finite(&[1.0, f64::INFINITY], "RF", &at).unwrap_err();
        assert_eq!(e, "channel RF: inf at row 1");
        let t = [0.0, 0.1, 0.2, 0.3];
        let w = clipping_warning(&[0.1, 4.0, -5.0, 0.2], (-5.0, 4.0), "RF", &t).unwrap();
        assert!(
            w.contains("2 samples (50.00 %)") && w.contains("t = 0.1000 s"),
            "{w}"
        );
        assert!(clipping_warning(&[0.1, 3.9, -4.9], (-5.0, 4.0), "RF", &t).is_none());
    }
}
