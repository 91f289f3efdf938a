//! Reading one trial from OpenSim storage files: processed EMG envelopes, the knee angle of an
//! inverse-kinematics file and, when there is one, the knee moment of an inverse-dynamics file
//! (the layout of the CEINMS-RT data: `emgFilt.sto`, `ik.sto`, `id.sto`), and optionally the
//! musculotendon lengths and knee moment arms of OpenSim's MuscleAnalysis.

use emgpipe_io::manifest::{AngleUnit, Manifest, OpenSimLayout, Trial};

use crate::checks::{file_clock, require_finite, FileClock};
use crate::text::storage::{parse_storage, Storage};
use crate::trial::{Clock, Findings, RawEncoder, RawEnvelope, RawGeometry, RawTrial};
use crate::IngestError;

/// A file's path (relative to the data root, as errors name it) and its text.
pub type NamedText<'a> = (&'a str, &'a str);

/// The texts of one trial's files.
pub struct OpenSimTexts<'a> {
    /// The processed envelopes (`.sto`).
    pub envelope: NamedText<'a>,
    /// The inverse kinematics (`.mot` or `.sto`).
    pub kinematics: NamedText<'a>,
    /// The inverse dynamics, when the layout has them.
    pub dynamics: Option<NamedText<'a>>,
    /// MuscleAnalysis lengths and knee moment arms.
    pub muscle_analysis: Option<(NamedText<'a>, NamedText<'a>)>,
}

/// The files of a trial, relative to the data root: envelopes, kinematics, dynamics, then
/// the MuscleAnalysis lengths and moment arms. `{trial}` in a file name is the trial's id
/// (MuscleAnalysis names its outputs after the analysis, e.g. `walk36_MuscleAnalysis_Length.sto`)
/// and `{subject}` the subject's.
pub fn trial_files(layout: &OpenSimLayout, trial: &Trial) -> Vec<String> {
    let join = |file: &str| {
        format!(
            "{}/{}",
            trial.path.trim_end_matches('/'),
            file.replace("{trial}", &trial.id)
                .replace("{subject}", &trial.subject)
        )
    };
    let mut files = vec![join(&layout.envelope_file), join(&layout.kinematics_file)];
    files.extend(layout.dynamics_file.as_deref().map(join));
    if let Some(analysis) = &layout.muscle_analysis {
        files.push(join(&analysis.length_file));
        files.push(join(&analysis.knee_moment_arm_file));
    }
    files
}

fn locate<'s>(storage: &'s Storage) -> impl Fn(usize) -> String + 's {
    move |k| {
        format!(
            "line {} (t = {:.4} s)",
            storage.row_lines[k],
            storage.time_s()[k]
        )
    }
}

fn column<'s>(storage: &'s Storage, label: &str) -> Result<&'s [f64], String> {
    storage.column(label).ok_or_else(|| {
        format!(
            "missing column {label} (the file has {})",
            storage.labels[1..].join(", ")
        )
    })
}

/// A series of another file (dynamics, MuscleAnalysis) on the kinematics file's rows: `None`
/// where that file has no sample. The file must run at the kinematics rate (within the
/// layout's tolerance, "the same clock"); samples within a quarter period of a kinematics row
/// are taken as they are, and a file on a shifted grid is linearly interpolated (with a
/// warning) inside its own span.
struct OnKinematics<'a> {
    times: &'a [f64],
    /// For each kinematics row, the other file's sample at the same time.
    rows: Vec<Option<usize>>,
    /// The other file is on a grid shifted against the kinematics rows.
    shifted: bool,
}

impl<'a> OnKinematics<'a> {
    fn align(
        other: &'a FileClock,
        ik: &FileClock,
        tolerance: f64,
        kinematics_file: &str,
    ) -> Result<Self, String> {
        let off = (other.rate_hz - ik.rate_hz).abs() / ik.rate_hz;
        if off > tolerance {
            return Err(format!(
                "its rate {:.4} Hz is {:.2} % off {kinematics_file}'s {:.4} Hz (tolerance {:.2} %): the files are not on one clock",
                other.rate_hz,
                100.0 * off,
                ik.rate_hz,
                100.0 * tolerance
            ));
        }
        let quarter = 0.25 / ik.rate_hz;
        let times = other.time_s.as_slice();
        let mut j = 0;
        let mut shifted = false;
        let rows = ik
            .time_s
            .iter()
            .map(|&t| {
                while j + 1 < times.len() && times[j + 1] <= t + quarter {
                    j += 1;
                }
                if (times[j] - t).abs() <= quarter {
                    Some(j)
                } else {
                    if t > times[0] && t < times[times.len() - 1] {
                        shifted = true;
                    }
                    None
                }
            })
            .collect();
        Ok(OnKinematics {
            times,
            rows,
            shifted,
        })
    }

    /// `values` (on the other file's clock) on the kinematics rows `at`.
    fn series(&self, values: &[f64], at: &[f64]) -> Vec<Option<f64>> {
        if self.shifted {
            let (first, last) = (self.times[0], self.times[self.times.len() - 1]);
            let interpolated = crate::checks::interpolate(self.times, values, at);
            return at
                .iter()
                .zip(interpolated)
                .map(|(t, v)| (*t >= first && *t <= last).then_some(v))
                .collect();
        }
        self.rows.iter().map(|r| r.map(|j| values[j])).collect()
    }
}

/// A value in a few significant digits, for messages (`-3.3e-28`, `0.000047`, `12.4`).
pub(crate) fn significant(value: f64) -> String {
    let magnitude = value.abs();
    if magnitude != 0.0 && !(1e-3..1e5).contains(&magnitude) {
        format!("{value:.2e}")
    } else {
        let text = format!("{value:.4}");
        let text = text.trim_end_matches('0').trim_end_matches('.');
        text.to_string()
    }
}

/// Decodes one OpenSim trial.
///
/// Every file keeps its own clock ([`file_clock`]): the envelopes may run at another rate
/// than the kinematics, and the dynamics and MuscleAnalysis files may cover another span. The
/// encoder rows (kinematics, dynamics, geometry) are the **analysis window**: where the
/// kinematics, the knee moment and every mapped unit's geometry all have samples, within the
/// trial's `window_s` when it declares one. The envelopes are kept whole, so conditioning can
/// use what comes before the window as history for the delay and the activation dynamics.
/// Times are the files' own (no new origin), so outputs line up with the lab's files.
pub fn read_opensim_trial(
    texts: &OpenSimTexts,
    manifest: &Manifest,
    trial: &Trial,
) -> Result<RawTrial, IngestError> {
    let layout = IngestError::section(manifest.opensim.as_ref(), "opensim")?;
    let at = |file: &str, message: String| IngestError::trial(file, &trial.id, message);
    let parse = |(file, text): (&str, &str)| -> Result<Storage, IngestError> {
        parse_storage(text).map_err(|e| at(file, e.to_string()))
    };
    let mut findings = Findings::default();
    let mut note = |file: &str, warnings: &[String]| {
        findings
            .warnings
            .extend(warnings.iter().map(|w| format!("{file}: {w}")));
    };
    // A file's own clock, checked against a declared rate within the layout's tolerance.
    let clock = |storage: &Storage, file: &str, declared: Option<f64>, what: &str| {
        file_clock(
            storage.time_s(),
            declared,
            layout.rate_tolerance,
            what,
            &locate(storage),
        )
        .map_err(|e| at(file, e))
    };

    let (envelope_file, _) = texts.envelope;
    let env = parse(texts.envelope)?;
    note(envelope_file, &env.warnings);
    let (env_clock, resampled) = clock(
        &env,
        envelope_file,
        manifest.sensors.emg_rate_hz,
        "envelope clock",
    )?;
    note(envelope_file, resampled.as_slice());

    let (kinematics_file, _) = texts.kinematics;
    let ik = parse(texts.kinematics)?;
    note(kinematics_file, &ik.warnings);
    let unit_says = |degrees: bool| if degrees { "deg" } else { "rad" };
    if let Some(in_degrees) = ik.in_degrees {
        let declared = layout.knee_angle.unit == AngleUnit::Deg;
        if in_degrees != declared {
            return Err(at(
                kinematics_file,
                format!(
                    "unit mismatch: the header says inDegrees={} but the manifest reads {} in {}",
                    if in_degrees { "yes" } else { "no" },
                    layout.knee_angle.column,
                    unit_says(declared)
                ),
            ));
        }
    }
    let (ik_clock, resampled) = clock(
        &ik,
        kinematics_file,
        manifest.sensors.declared_encoder_rate_hz(),
        "kinematics clock",
    )?;
    note(kinematics_file, resampled.as_slice());
    let angle_rad = |spec: &emgpipe_io::manifest::KneeAngleColumn, sign: f64| {
        let values = column(&ik, &spec.column).map_err(|e| at(kinematics_file, e))?;
        require_finite(values, &spec.column, &locate(&ik)).map_err(|e| at(kinematics_file, e))?;
        let offset = spec.offset_deg.to_radians();
        Ok::<_, IngestError>(
            ik_clock
                .values(values)
                .iter()
                .map(|v| sign * spec.unit.to_radians(*v) + offset)
                .collect::<Vec<f64>>(),
        )
    };
    let knee_angle_rad = angle_rad(
        &layout.knee_angle,
        trial.knee_angle_sign.unwrap_or(layout.knee_angle.sign),
    )?;
    let mut second_joint_rad: [Vec<f64>; 2] = Default::default();
    for (j, spec) in [&layout.hip_flexion, &layout.ankle_angle]
        .into_iter()
        .enumerate()
    {
        if let Some(spec) = spec {
            second_joint_rad[j] = angle_rad(spec, spec.sign)?;
        }
    }

    // Every series on the kinematics rows, `None` where its file has no sample.
    let rows = ik_clock.time_s.len();
    let mut spans: Vec<(String, f64, f64)> = vec![(
        kinematics_file.to_string(),
        ik_clock.time_s[0],
        ik_clock.time_s[rows - 1],
    )];
    let knee_moment_nm: Vec<Option<f64>> = match (texts.dynamics, &layout.knee_moment_column) {
        (Some(source @ (dynamics_file, _)), Some(label)) => {
            let id = parse(source)?;
            note(dynamics_file, &id.warnings);
            let (id_clock, resampled) = clock(&id, dynamics_file, None, "dynamics clock")?;
            note(dynamics_file, resampled.as_slice());
            let aligned =
                OnKinematics::align(&id_clock, &ik_clock, layout.rate_tolerance, kinematics_file)
                    .map_err(|e| at(dynamics_file, e))?;
            let moment = column(&id, label).map_err(|e| at(dynamics_file, e))?;
            require_finite(moment, label, &locate(&id)).map_err(|e| at(dynamics_file, e))?;
            let on_clock: Vec<f64> = id_clock
                .values(moment)
                .iter()
                .map(|m| layout.knee_moment_sign * m)
                .collect();
            if aligned.shifted {
                note(
                    dynamics_file,
                    &[format!(
                        "not sample-aligned with {kinematics_file}: interpolated onto its rows"
                    )],
                );
            }
            spans.push((
                dynamics_file.to_string(),
                id_clock.time_s[0],
                id_clock.time_s[id_clock.time_s.len() - 1],
            ));
            aligned.series(&on_clock, &ik_clock.time_s)
        }
        (None, Some(label)) => {
            return Err(IngestError::Manifest {
                message: format!("knee_moment_column = {label:?} needs a dynamics_file"),
            })
        }
        _ => vec![None; rows],
    };

    struct UnitSeries {
        unit: String,
        muscle: String,
        length_m: Vec<Option<f64>>,
        moment_arm_m: Vec<Option<f64>>,
    }
    let mut units: Vec<UnitSeries> = Vec::new();
    if let (Some(analysis), Some((lengths, arms))) =
        (&layout.muscle_analysis, texts.muscle_analysis)
    {
        let lengths_file = lengths.0;
        let arms_file = arms.0;
        let lengths = parse(lengths)?;
        let arms = parse(arms)?;
        let mut aligned = Vec::new();
        for (file, storage) in [(lengths_file, &lengths), (arms_file, &arms)] {
            note(file, &storage.warnings);
            let (own, resampled) = clock(storage, file, None, "MuscleAnalysis clock")?;
            note(file, resampled.as_slice());
            spans.push((
                file.to_string(),
                own.time_s[0],
                own.time_s[own.time_s.len() - 1],
            ));
            aligned.push(own);
        }
        let length_rows = OnKinematics::align(
            &aligned[0],
            &ik_clock,
            layout.rate_tolerance,
            kinematics_file,
        )
        .map_err(|e| at(lengths_file, e))?;
        let arm_rows = OnKinematics::align(
            &aligned[1],
            &ik_clock,
            layout.rate_tolerance,
            kinematics_file,
        )
        .map_err(|e| at(arms_file, e))?;
        for (unit, muscle) in &analysis.units {
            let read = |file: &str, storage: &Storage| {
                let values = column(storage, unit).map_err(|e| at(file, e))?;
                require_finite(values, unit, &locate(storage)).map_err(|e| at(file, e))?;
                Ok::<_, IngestError>(values.to_vec())
            };
            let length_m = read(lengths_file, &lengths)?;
            if let Some(k) = length_m.iter().position(|l| *l <= 0.0) {
                return Err(at(
                    lengths_file,
                    format!(
                        "unit {unit}: musculotendon length {} m at {} (a length is > 0)",
                        length_m[k],
                        locate(&lengths)(k)
                    ),
                ));
            }
            let arm_m: Vec<f64> = read(arms_file, &arms)?
                .iter()
                .map(|r| analysis.moment_arm_sign * r)
                .collect();
            units.push(UnitSeries {
                unit: unit.clone(),
                muscle: muscle.clone(),
                length_m: length_rows.series(&aligned[0].values(&length_m), &ik_clock.time_s),
                moment_arm_m: arm_rows.series(&aligned[1].values(&arm_m), &ik_clock.time_s),
            });
        }
    }

    // The analysis window: the rows where every series has a sample, inside `window_s`.
    let complete = |k: usize| {
        (texts.dynamics.is_none() || knee_moment_nm[k].is_some())
            && units
                .iter()
                .all(|u| u.length_m[k].is_some() && u.moment_arm_m[k].is_some())
    };
    let quarter = 0.25 / ik_clock.rate_hz;
    let inside_declared = |t: f64| {
        trial
            .window_s
            .is_none_or(|[t0, t1]| t >= t0 - quarter && t <= t1 + quarter)
    };
    let keep: Vec<usize> = (0..rows)
        .filter(|&k| complete(k) && inside_declared(ik_clock.time_s[k]))
        .collect();
    let describe_spans = || {
        spans
            .iter()
            .map(|(file, a, b)| format!("{file} {}–{} s", significant(*a), significant(*b)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (Some(&first), Some(&last)) = (keep.first(), keep.last()) else {
        let declared = trial
            .window_s
            .map(|[a, b]| format!(" and window_s [{a}, {b}]"))
            .unwrap_or_default();
        return Err(at(
            kinematics_file,
            format!(
                "no analysis window: no row where every file has a sample{declared} ({})",
                describe_spans()
            ),
        ));
    };
    if last + 1 - first != keep.len() {
        let hole = (first..=last).find(|k| !keep.contains(k)).unwrap_or(first);
        return Err(at(
            kinematics_file,
            format!(
                "the analysis window has a hole at t = {} s (a file misses that row): {}",
                significant(ik_clock.time_s[hole]),
                describe_spans()
            ),
        ));
    }
    if let Some([t0, t1]) = trial.window_s {
        let (a, b) = (ik_clock.time_s[first], ik_clock.time_s[last]);
        if a > t0 + quarter || b < t1 - quarter {
            return Err(at(
                kinematics_file,
                format!(
                    "window_s [{t0}, {t1}] is not covered by the data: every file has samples only over {}–{} s ({})",
                    significant(a),
                    significant(b),
                    describe_spans()
                ),
            ));
        }
    }
    let window = first..last + 1;
    let crop = |v: &[f64]| v[window.clone()].to_vec();
    let crop_some = |v: &[Option<f64>]| v[window.clone()].to_vec();

    let mut envelope = RawEnvelope {
        normalization: layout.envelope_normalization.clone(),
        clock: Clock {
            rate_hz: env_clock.rate_hz,
            sample_index: env_clock.sample_index.clone(),
            time_s: env_clock.time_s.clone(),
        },
        ..RawEnvelope::default()
    };
    findings.emg_rate_hz = Some(env_clock.rate_hz);
    findings.add_clock(&env_clock.report, envelope_file);
    for channel in &manifest.channels {
        let values = column(&env, &channel.name).map_err(|e| at(envelope_file, e))?;
        require_finite(values, &channel.name, &locate(&env)).map_err(|e| at(envelope_file, e))?;
        // A negative envelope is worth a warning only beyond rounding: below 1e-12 of the
        // channel's range it is the last bits of a filter (−3e-28), not a sign problem.
        let (low, high) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let floor = -1e-12 * (high - low).abs();
        if let Some(k) = values.iter().position(|v| *v < floor) {
            let count = values.iter().filter(|v| **v < floor).count();
            findings.warnings.push(format!(
                "{envelope_file}: channel {}: {count} negative envelope sample{} (the lowest {}), the first {} at {}",
                channel.name,
                if count == 1 { "" } else { "s" },
                significant(low),
                significant(values[k]),
                locate(&env)(k)
            ));
        }
        envelope.channels.push(channel.name.clone());
        envelope.muscles.push(channel.muscle.clone());
        envelope.values.push(env_clock.values(values));
    }

    findings.kinematics_rate_hz = Some(ik_clock.rate_hz);
    findings.add_clock(&ik_clock.report, kinematics_file);
    let sample_index = ik_clock.sample_index[window.clone()].to_vec();
    let time_s = crop(&ik_clock.time_s);
    let rate_hz = manifest
        .sensors
        .declared_encoder_rate_hz()
        .or_else(|| Clock::rate_of(&sample_index, &time_s))
        .unwrap_or(ik_clock.rate_hz);
    let encoder = RawEncoder {
        clock: Clock {
            rate_hz,
            sample_index,
            time_s,
        },
        knee_angle_rad: crop(&knee_angle_rad).into_iter().map(Some).collect(),
        motor_position_rad: vec![None; window.len()],
        spring_deflection_rad: vec![None; window.len()],
        knee_moment_nm: crop_some(&knee_moment_nm),
        second_joint_rad: second_joint_rad.map(|v| {
            if v.is_empty() {
                v.into_iter().map(Some).collect()
            } else {
                crop(&v).into_iter().map(Some).collect()
            }
        }),
        geometry: units
            .into_iter()
            .map(|u| RawGeometry {
                unit: u.unit,
                muscle: u.muscle,
                mtu_length_m: crop_some(&u.length_m).into_iter().flatten().collect(),
                knee_moment_arm_m: crop_some(&u.moment_arm_m).into_iter().flatten().collect(),
            })
            .collect(),
    };
    Ok(RawTrial {
        subject_id: trial.subject.clone(),
        trial_id: trial.id.clone(),
        emg: Default::default(),
        encoder,
        envelope: Some(envelope),
        findings,
    })
}
