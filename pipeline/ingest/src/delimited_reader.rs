//! Reading one trial from delimited text: raw EMG columns and, optionally, a knee-angle column on
//! the same row clock (the layout of the UCI lower-limb files).

use emgpipe_io::manifest::{DelimitedLayout, HeaderStyle, Manifest, Trial};

use crate::checks::{check_clock, clipping_warning, require_finite};
use crate::text::delimited::{parse_delimited, Delimited, DelimitedOptions};
use crate::trial::{Clock, Findings, RawEmg, RawEncoder, RawTrial};
use crate::IngestError;

/// A channel line of a Biometrics DataLOG header:
/// `Channel 1: 'RF', 5681 values, engineering units: mV, no filters.`
#[derive(Debug, Clone, PartialEq)]
struct DatalogChannel {
    name: String,
    values: Option<usize>,
    unit: Option<String>,
}

fn datalog_channels(header: &[String]) -> Vec<DatalogChannel> {
    header
        .iter()
        .filter(|l| l.trim_start().starts_with("Channel"))
        .filter_map(|l| {
            let (_, rest) = l.split_once('\'')?;
            let (name, rest) = rest.split_once('\'')?;
            let values = rest
                .split(',')
                .find_map(|p| p.trim().strip_suffix(" values")?.trim().parse().ok());
            let unit = rest.split(',').find_map(|p| {
                Some(
                    p.trim()
                        .strip_prefix("engineering units:")?
                        .trim()
                        .to_string(),
                )
            });
            Some(DatalogChannel {
                name: name.to_string(),
                values,
                unit,
            })
        })
        .collect()
}

/// Checks the header's declared units and counts against the manifest.
fn check_header(
    table: &Delimited,
    layout: &DelimitedLayout,
    manifest: &Manifest,
    present: &dyn Fn(&str) -> usize,
    findings: &mut Findings,
) -> Result<(), String> {
    if layout.header_style != HeaderStyle::Datalog {
        return Ok(());
    }
    let declared = datalog_channels(&table.header);
    if declared.is_empty() {
        findings.warnings.push(
            "header_style = datalog but the header has no `Channel n: 'NAME', …` lines".into(),
        );
    }
    let knee = layout.knee_angle.as_ref();
    for d in &declared {
        let expected = if manifest.channels.iter().any(|c| c.name == d.name) {
            Some(layout.emg_unit.symbol().to_string())
        } else if knee.is_some_and(|k| k.column == d.name) {
            knee.map(|k| format!("{:?}", k.unit).to_lowercase())
        } else {
            None
        };
        if let (Some(expected), Some(unit)) = (expected, &d.unit) {
            if !unit.eq_ignore_ascii_case(&expected) {
                return Err(format!(
                    "unit mismatch: the header declares channel {} in {unit}, the manifest reads it in {expected}",
                    d.name
                ));
            }
        }
        if let Some(count) = d.values {
            let rows = present(&d.name);
            // DataLOG counts the knee angle at its 50 Hz acquisition rate, not the rows it was
            // interpolated onto, so only the EMG counts are comparable.
            if manifest.channels.iter().any(|c| c.name == d.name) && rows != count {
                findings.warnings.push(format!(
                    "channel {}: the header declares {count} values, the file holds {rows}{}",
                    d.name,
                    if rows < count { " (truncated?)" } else { "" }
                ));
            }
        }
    }
    Ok(())
}

/// Decodes one delimited-text trial.
pub fn read_delimited_trial(
    text: &str,
    manifest: &Manifest,
    trial: &Trial,
) -> Result<RawTrial, IngestError> {
    let layout = IngestError::section(manifest.delimited.as_ref(), "delimited")?;
    let at = |message: String| IngestError::trial(&trial.path, &trial.id, message);
    let delimiter = layout
        .delimiter_char()
        .map_err(|message| IngestError::Manifest { message })?;
    let table = parse_delimited(
        text,
        &DelimitedOptions {
            delimiter,
            header_lines: layout.header_lines,
            columns: layout.columns.as_deref(),
            bad_fields: layout.bad_fields,
        },
    )
    .map_err(|e| at(e.to_string()))?;
    let mut findings = Findings {
        warnings: table.warnings.clone(),
        ..Findings::default()
    };
    let rate = manifest
        .sensors
        .required_emg_rate_hz()
        .map_err(|message| IngestError::Manifest { message })?;
    let column = |label: &str| {
        table.column(label).ok_or_else(|| {
            at(format!(
                "missing column {label} (the file has {})",
                table.labels.join(", ")
            ))
        })
    };
    let rows = table.row_lines.len();
    let time_s: Vec<Option<f64>> = match &layout.time_column {
        Some(label) => column(label)?.to_vec(),
        None => (0..rows).map(|k| Some(k as f64 / rate)).collect(),
    };
    let present = |label: &str| {
        table
            .column(label)
            .map(|c| c.iter().filter(|v| v.is_some()).count())
            .unwrap_or(0)
    };
    check_header(&table, layout, manifest, &present, &mut findings).map_err(&at)?;

    // The EMG clock: rows where the first channel has a value; every channel must agree.
    let mut emg = RawEmg {
        clock: Clock::at(rate),
        ..RawEmg::default()
    };
    let emg_columns: Vec<&[Option<f64>]> = manifest
        .channels
        .iter()
        .map(|c| column(&c.name))
        .collect::<Result<_, _>>()?;
    let emg_rows: Vec<usize> = match emg_columns.first() {
        Some(first) => (0..rows).filter(|&k| first[k].is_some()).collect(),
        None => Vec::new(),
    };
    for (c, channel) in manifest.channels.iter().enumerate() {
        let values = emg_columns[c];
        if let Some(k) = (0..rows).find(|&k| values[k].is_some() != emg_columns[0][k].is_some()) {
            let (this, first) = if values[k].is_some() {
                ("has a value", "has none")
            } else {
                ("has no value", "has one")
            };
            return Err(at(format!(
                "line {}: channel {} {this} where channel {} {first}",
                table.row_lines[k], channel.name, manifest.channels[0].name,
            )));
        }
        emg.channels.push(channel.name.clone());
        emg.muscles.push(channel.muscle.clone());
        emg.values_v.push(
            emg_rows
                .iter()
                .map(|&k| values[k].unwrap_or(f64::NAN) * layout.emg_unit.volts_per_unit())
                .collect(),
        );
    }
    let clock_of = |selected: &[usize], rate: f64, what: &str| -> Result<_, IngestError> {
        let times: Vec<f64> = selected
            .iter()
            .map(|&k| time_s[k].unwrap_or(f64::NAN))
            .collect();
        let line = |i: usize| format!("line {}", table.row_lines[selected[i]]);
        let (index, report) =
            check_clock(&times, rate, layout.rate_tolerance, what, &line).map_err(&at)?;
        Ok((times, index, report))
    };
    if !emg_rows.is_empty() {
        let (times, index, report) = clock_of(&emg_rows, rate, "EMG clock")?;
        for (c, channel) in manifest.channels.iter().enumerate() {
            let locate = |i: usize| {
                format!(
                    "line {} (t = {:.4} s)",
                    table.row_lines[emg_rows[i]], times[i]
                )
            };
            require_finite(&emg.values_v[c], &channel.name, &locate).map_err(&at)?;
            if let Some(rails) = crate::mcap_reader::rails_v(manifest) {
                findings.warnings.extend(clipping_warning(
                    &emg.values_v[c],
                    rails,
                    &channel.name,
                    &times,
                ));
            }
        }
        findings.emg_rate_hz = Some(report.measured_rate_hz);
        findings.add_clock(&report, "EMG");
        emg.clock.sample_index = index;
        emg.clock.time_s = times;
    } else if !manifest.channels.is_empty() {
        return Err(at("no EMG samples".into()));
    }

    let mut encoder = RawEncoder {
        clock: Clock::at(rate),
        ..RawEncoder::default()
    };
    // A knee angle at its own, lower rate (sensors.encoder_rate_hz), held on the row clock: one
    // sample every `row rate / its rate` rows. Without encoder_rate_hz it is on the row clock.
    let knee_rate = manifest.sensors.encoder_rate_hz.unwrap_or(rate);
    let every = (rate / knee_rate).round() as usize;
    if every == 0 || ((rate / knee_rate) - every as f64).abs() > 1e-9 {
        return Err(IngestError::Manifest {
            message: format!(
                "encoder_rate_hz {knee_rate} must divide the {rate} Hz row clock of a delimited file"
            ),
        });
    }
    encoder.clock.rate_hz = knee_rate;
    if let Some(knee) = &layout.knee_angle {
        let values = column(&knee.column)?;
        let knee_rows: Vec<usize> = (0..rows)
            .filter(|&k| values[k].is_some() && k % every == 0)
            .collect();
        if knee_rows.is_empty() {
            return Err(at(format!("column {}: no knee-angle samples", knee.column)));
        }
        let (times, index, report) = clock_of(&knee_rows, knee_rate, "knee-angle clock")?;
        let angle: Vec<f64> = knee_rows.iter().map(|&k| values[k].unwrap()).collect();
        let locate = |i: usize| format!("line {}", table.row_lines[knee_rows[i]]);
        require_finite(&angle, &knee.column, &locate).map_err(&at)?;
        let sign = trial.knee_angle_sign.unwrap_or(knee.sign);
        let offset = knee.offset_deg.to_radians();
        encoder.knee_angle_rad = angle
            .iter()
            .map(|v| Some(sign * knee.unit.to_radians(*v) + offset))
            .collect();
        findings.kinematics_rate_hz = Some(report.measured_rate_hz);
        findings.add_clock(&report, "knee angle");
        encoder.clock.sample_index = index;
        encoder.clock.time_s = times;
    }
    let n = encoder.clock.len();
    encoder.motor_position_rad = vec![None; n];
    encoder.spring_deflection_rad = vec![None; n];
    encoder.knee_moment_nm = vec![None; n];
    // One origin for both clocks: the earliest sample of either.
    let origin = emg
        .clock
        .time_s
        .first()
        .copied()
        .unwrap_or(f64::INFINITY)
        .min(
            encoder
                .clock
                .time_s
                .first()
                .copied()
                .unwrap_or(f64::INFINITY),
        );
    if origin.is_finite() {
        emg.clock.time_s.iter_mut().for_each(|t| *t -= origin);
        encoder.clock.time_s.iter_mut().for_each(|t| *t -= origin);
    }
    Ok(RawTrial::of_emg(trial, emg, encoder, findings))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datalog_header_lines_are_understood() {
        let header = vec![
            "File Name: 1Nmar.log".to_string(),
            "Channel 1: 'RF', 5681 values, engineering units: mV, no filters.".to_string(),
            "Channel 5: 'FX', 285 values, engineering units: deg, no filters, extrapolated from 50 to 1000 samples per second.".to_string(),
        ];
        let d = datalog_channels(&header);
        assert_eq!(
            d,
            vec![
                DatalogChannel {
                    name: "RF".into(),
                    values: Some(5681),
                    unit: Some("mV".into())
                },
                DatalogChannel {
                    name: "FX".into(),
                    values: Some(285),
                    unit: Some("deg".into())
                }
            ]
        );
    }
}
