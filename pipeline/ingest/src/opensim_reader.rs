//! Reading one trial from OpenSim storage files: processed EMG envelopes, the knee angle of an
//! inverse-kinematics file and, when there is one, the knee moment of an inverse-dynamics file
//! (the layout of the CEINMS-RT data: `emgFilt.sto`, `ik.sto`, `id.sto`), and optionally the
//! musculotendon lengths and knee moment arms of OpenSim's MuscleAnalysis.

use emgpipe_io::manifest::{AngleUnit, Manifest, OpenSimLayout, Trial};

use crate::checks::{check_clock, require_finite};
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
/// (MuscleAnalysis names its outputs after the analysis, e.g. `walk36_MuscleAnalysis_Length.sto`).
pub fn trial_files(layout: &OpenSimLayout, trial: &Trial) -> Vec<String> {
    let join = |file: &str| {
        format!(
            "{}/{}",
            trial.path.trim_end_matches('/'),
            file.replace("{trial}", &trial.id)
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

/// Whether `other` (dynamics, MuscleAnalysis) is on the kinematics file's clock, row for row
/// (to a quarter sample).
fn same_clock(
    other: &Storage,
    ik: &Storage,
    kinematics_file: &str,
    kinematics_rate: f64,
) -> Result<(), String> {
    if other.rows() != ik.rows() {
        return Err(format!(
            "{} rows, {kinematics_file} has {}: the files are not on one clock",
            other.rows(),
            ik.rows()
        ));
    }
    if let Some(k) = (0..other.rows())
        .find(|&k| (other.time_s()[k] - ik.time_s()[k]).abs() > 0.25 / kinematics_rate)
    {
        return Err(format!(
            "time {} s at line {} differs from {kinematics_file}'s {} s on the same row",
            other.time_s()[k],
            other.row_lines[k],
            ik.time_s()[k]
        ));
    }
    Ok(())
}

/// Decodes one OpenSim trial.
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
    // A file's clock against the manifest's rate, within the layout's tolerance.
    let clock = |storage: &Storage, file: &str, rate_hz: f64, what: &str| {
        check_clock(
            storage.time_s(),
            rate_hz,
            layout.rate_tolerance,
            what,
            &locate(storage),
        )
        .map_err(|e| at(file, e))
    };
    let mut findings = Findings::default();
    let envelope_rate = manifest.sensors.emg_rate_hz;
    let kinematics_rate = manifest.sensors.encoder_rate_hz.unwrap_or(envelope_rate);

    let (envelope_file, _) = texts.envelope;
    let env = parse(texts.envelope)?;
    let prefix = |file: &str, warnings: &[String]| {
        warnings
            .iter()
            .map(|w| format!("{file}: {w}"))
            .collect::<Vec<_>>()
    };
    findings
        .warnings
        .extend(prefix(envelope_file, &env.warnings));
    let (env_index, env_clock) = clock(&env, envelope_file, envelope_rate, "envelope clock")?;
    findings.emg_rate_hz = Some(env_clock.measured_rate_hz);
    findings.add_clock(&env_clock, envelope_file);
    let mut envelope = RawEnvelope {
        normalization: layout.envelope_normalization.clone(),
        clock: Clock {
            sample_index: env_index,
            ..Clock::at(envelope_rate)
        },
        ..RawEnvelope::default()
    };
    for channel in &manifest.channels {
        let values = column(&env, &channel.name).map_err(|e| at(envelope_file, e))?;
        require_finite(values, &channel.name, &locate(&env)).map_err(|e| at(envelope_file, e))?;
        if let Some(k) = values.iter().position(|v| *v < 0.0) {
            findings.warnings.push(format!(
                "{envelope_file}: channel {}: negative envelope {} at {}",
                channel.name,
                values[k],
                locate(&env)(k)
            ));
        }
        envelope.channels.push(channel.name.clone());
        envelope.muscles.push(channel.muscle.clone());
        envelope.values.push(values.to_vec());
    }

    let (kinematics_file, _) = texts.kinematics;
    let ik = parse(texts.kinematics)?;
    findings
        .warnings
        .extend(prefix(kinematics_file, &ik.warnings));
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
    let (ik_index, ik_clock) = clock(&ik, kinematics_file, kinematics_rate, "kinematics clock")?;
    findings.kinematics_rate_hz = Some(ik_clock.measured_rate_hz);
    findings.add_clock(&ik_clock, kinematics_file);
    let angle = column(&ik, &layout.knee_angle.column).map_err(|e| at(kinematics_file, e))?;
    require_finite(angle, &layout.knee_angle.column, &locate(&ik))
        .map_err(|e| at(kinematics_file, e))?;
    let sign = trial.knee_angle_sign.unwrap_or(layout.knee_angle.sign);
    let offset = layout.knee_angle.offset_deg.to_radians();
    let knee_angle_rad = angle
        .iter()
        .map(|v| Some(sign * layout.knee_angle.unit.to_radians(*v) + offset))
        .collect();

    let mut second_joint_rad: [Vec<Option<f64>>; 2] = Default::default();
    for (j, spec) in [&layout.hip_flexion, &layout.ankle_angle]
        .into_iter()
        .enumerate()
    {
        let Some(spec) = spec else { continue };
        let values = column(&ik, &spec.column).map_err(|e| at(kinematics_file, e))?;
        require_finite(values, &spec.column, &locate(&ik)).map_err(|e| at(kinematics_file, e))?;
        let offset = spec.offset_deg.to_radians();
        second_joint_rad[j] = values
            .iter()
            .map(|v| Some(spec.sign * spec.unit.to_radians(*v) + offset))
            .collect();
    }

    let knee_moment_nm = match (texts.dynamics, &layout.knee_moment_column) {
        (Some(source @ (dynamics_file, _)), Some(label)) => {
            let id = parse(source)?;
            findings
                .warnings
                .extend(prefix(dynamics_file, &id.warnings));
            same_clock(&id, &ik, kinematics_file, kinematics_rate)
                .map_err(|e| at(dynamics_file, e))?;
            let moment = column(&id, label).map_err(|e| at(dynamics_file, e))?;
            require_finite(moment, label, &locate(&id)).map_err(|e| at(dynamics_file, e))?;
            moment
                .iter()
                .map(|m| Some(layout.knee_moment_sign * m))
                .collect()
        }
        (None, Some(label)) => {
            return Err(IngestError::Manifest {
                message: format!("knee_moment_column = {label:?} needs a dynamics_file"),
            })
        }
        _ => vec![None; ik.rows()],
    };

    let mut geometry = Vec::new();
    if let (Some(analysis), Some((lengths, arms))) =
        (&layout.muscle_analysis, texts.muscle_analysis)
    {
        let lengths_file = lengths.0;
        let arms_file = arms.0;
        let lengths = parse(lengths)?;
        let arms = parse(arms)?;
        for (file, storage) in [(lengths_file, &lengths), (arms_file, &arms)] {
            findings.warnings.extend(prefix(file, &storage.warnings));
            same_clock(storage, &ik, kinematics_file, kinematics_rate).map_err(|e| at(file, e))?;
        }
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
            geometry.push(RawGeometry {
                unit: unit.clone(),
                muscle: muscle.clone(),
                mtu_length_m: length_m,
                knee_moment_arm_m: read(arms_file, &arms)?
                    .iter()
                    .map(|r| analysis.moment_arm_sign * r)
                    .collect(),
            });
        }
    }

    let origin = env.time_s()[0].min(ik.time_s()[0]);
    envelope.clock.time_s = env.time_s().iter().map(|t| t - origin).collect();
    let encoder = RawEncoder {
        clock: Clock {
            rate_hz: kinematics_rate,
            sample_index: ik_index,
            time_s: ik.time_s().iter().map(|t| t - origin).collect(),
        },
        knee_angle_rad,
        motor_position_rad: vec![None; ik.rows()],
        spring_deflection_rad: vec![None; ik.rows()],
        knee_moment_nm,
        second_joint_rad,
        geometry,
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
