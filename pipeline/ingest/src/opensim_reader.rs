//! Reading one trial from OpenSim storage files: processed EMG envelopes, the knee angle of an
//! inverse-kinematics file and, when there is one, the knee moment of an inverse-dynamics file
//! (the layout of the CEINMS-RT data: `emgFilt.sto`, `ik.sto`, `id.sto`).

use emgpipe_io::manifest::{AngleUnit, Manifest, OpenSimLayout, Trial};

use crate::checks::{check_clock, require_finite};
use crate::text::storage::{parse_storage, Storage};
use crate::trial::{Findings, RawEncoder, RawEnvelope, RawTrial};
use crate::IngestError;

/// The texts of one trial's files, with the paths (relative to the data root) errors name.
pub struct OpenSimTexts<'a> {
    pub envelope: (&'a str, &'a str),
    pub kinematics: (&'a str, &'a str),
    pub dynamics: Option<(&'a str, &'a str)>,
}

/// The files of a trial, relative to the data root: envelopes, kinematics, dynamics.
pub fn trial_files(layout: &OpenSimLayout, trial: &Trial) -> Vec<String> {
    let join = |file: &str| format!("{}/{file}", trial.path.trim_end_matches('/'));
    let mut files = vec![join(&layout.envelope_file), join(&layout.kinematics_file)];
    files.extend(layout.dynamics_file.as_deref().map(join));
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

/// Decodes one OpenSim trial.
pub fn read_opensim_trial(
    texts: &OpenSimTexts,
    manifest: &Manifest,
    trial: &Trial,
) -> Result<RawTrial, IngestError> {
    let layout = manifest
        .opensim
        .as_ref()
        .ok_or_else(|| IngestError::Manifest {
            message: "format is opensim but the manifest has no [opensim] section".into(),
        })?;
    let at = |file: &str, message: String| IngestError::Trial {
        file: file.to_string(),
        trial: trial.id.clone(),
        message,
    };
    let parse = |(file, text): (&str, &str)| -> Result<Storage, IngestError> {
        parse_storage(text).map_err(|e| at(file, e.to_string()))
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
    let (env_index, env_clock) = check_clock(
        env.time_s(),
        envelope_rate,
        layout.rate_tolerance,
        "envelope clock",
        &locate(&env),
    )
    .map_err(|e| at(envelope_file, e))?;
    findings.emg_rate_hz = Some(env_clock.measured_rate_hz);
    findings.add_clock(&env_clock, envelope_file);
    let mut envelope = RawEnvelope {
        normalization: layout.envelope_normalization.clone(),
        rate_hz: envelope_rate,
        sample_index: env_index,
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
    let (ik_index, ik_clock) = check_clock(
        ik.time_s(),
        kinematics_rate,
        layout.rate_tolerance,
        "kinematics clock",
        &locate(&ik),
    )
    .map_err(|e| at(kinematics_file, e))?;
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
            if id.rows() != ik.rows() {
                return Err(at(
                    dynamics_file,
                    format!(
                        "{} rows, {kinematics_file} has {}: the files are not on one clock",
                        id.rows(),
                        ik.rows()
                    ),
                ));
            }
            if let Some(k) = (0..id.rows())
                .find(|&k| (id.time_s()[k] - ik.time_s()[k]).abs() > 0.25 / kinematics_rate)
            {
                return Err(at(
                    dynamics_file,
                    format!(
                        "time {} s at line {} differs from {kinematics_file}'s {} s on the same row",
                        id.time_s()[k],
                        id.row_lines[k],
                        ik.time_s()[k]
                    ),
                ));
            }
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

    let origin = env.time_s()[0].min(ik.time_s()[0]);
    envelope.time_s = env.time_s().iter().map(|t| t - origin).collect();
    let encoder = RawEncoder {
        rate_hz: kinematics_rate,
        sample_index: ik_index,
        time_s: ik.time_s().iter().map(|t| t - origin).collect(),
        knee_angle_rad,
        motor_position_rad: vec![None; ik.rows()],
        spring_deflection_rad: vec![None; ik.rows()],
        knee_moment_nm,
        second_joint_rad,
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
