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
