//! Parameter sets in and out of CEINMS and OpenSim: `emgpipe nominal` (a nominal set from a
//! subject XML or an OpenSim model and the sweep tables) and `emgpipe ceinms-subject`.

use super::*;

pub(super) fn ceinms_subject_command(args: &CeinmsSubjectArgs) -> Result<ExitCode> {
    use emgpipe_model::nominal::{write_ceinms_subject, CeinmsUpdate};
    let CeinmsSubjectArgs {
        calibration,
        subject,
        nominal,
        template,
        side,
        out,
    } = args;
    let read = |p: &std::path::Path| {
        std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
    };
    let fitted =
        emgpipe_calibrate::read_fitted_parameters(calibration).map_err(anyhow::Error::msg)?;
    let fit = fitted.get(subject).ok_or_else(|| {
        let mut known: Vec<&String> = fitted.keys().collect();
        known.sort();
        anyhow::anyhow!(
            "{}: no subject {subject:?} (it has {known:?})",
            calibration.display()
        )
    })?;
    let set =
        emgpipe_model::ParameterSet::from_toml(&read(nominal)?, &nominal.display().to_string())
            .map_err(anyhow::Error::msg)?;
    let mut updates = Vec::new();
    let mut not_written = Vec::new();
    for (&muscle, p) in fit.muscles.iter().zip(&fit.parameters) {
        let record = set.record(muscle).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no unit {} (the calibration has it)",
                nominal.display(),
                muscle.name()
            )
        })?;
        let unit = record
            .source_name
            .clone()
            .unwrap_or_else(|| format!("{}{side}", muscle.gait2392_name()));
        let c0_shift_m = p.length.c0_m - record.length_c0_m;
        updates.push(CeinmsUpdate {
            unit: unit.clone(),
            max_force_n: p.max_isometric_force_n,
            pennation_deg: p.pennation_at_optimal_rad.to_degrees(),
            optimal_fiber_length_m: p.optimal_fiber_length_m,
            tendon_slack_length_m: record.tendon_slack_length_m - c0_shift_m,
        });
        not_written.push(format!(
            "{unit}: C1 {:+.2} mm/rad, C2 {:+.2} mm/rad² from nominal, A {:.3}",
            1e3 * (p.length.c1_m_per_rad - record.length_c1_m_per_rad),
            1e3 * (p.length.c2_m_per_rad2 - record.length_c2_m_per_rad2),
            p.activation_shape
        ));
    }
    let text = write_ceinms_subject(&read(template)?, &template.display().to_string(), &updates)
        .map_err(anyhow::Error::msg)?;
    emgpipe_io::parquet_io::write_bytes_atomic(out, text.as_bytes()).map_err(anyhow::Error::msg)?;
    println!(
        "CEINMS subject with {} calibrated units: {}",
        updates.len(),
        out.display()
    );
    println!(
        "not representable in a CEINMS subject file (kept out): delay {:.0} ms, activation dynamics {:?}, and per unit:",
        1e3 * fit.timing.delay_s,
        fit.timing.settings.dynamics
    );
    for line in not_written {
        println!("  {line}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Where `emgpipe nominal` takes the muscle properties from.
enum PropertySource<'a> {
    CeinmsSubject(&'a std::path::Path),
    Osim(&'a std::path::Path),
}

pub(super) fn nominal_command(args: &NominalArgs) -> Result<ExitCode> {
    use emgpipe_model::nominal::{
        nominal_from_ceinms, read_ceinms_subject, read_osim_muscles, SweepTable,
    };
    let NominalArgs {
        subject_xml,
        osim,
        knee_hip_sweep: knee_hip,
        knee_ankle_sweep: knee_ankle,
        muscles,
        side,
        degree,
        name,
        out,
    } = args;
    let properties = match (subject_xml, osim) {
        (Some(xml), _) => PropertySource::CeinmsSubject(xml),
        (None, Some(osim)) => PropertySource::Osim(osim),
        // clap requires one of the two; this is for a caller that bypasses it.
        (None, None) => anyhow::bail!("give the muscle properties: --subject-xml or --osim"),
    };
    let read = |p: &std::path::Path| {
        std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
    };
    let (source_flag, source_path) = match properties {
        PropertySource::CeinmsSubject(p) => ("--subject-xml", p),
        PropertySource::Osim(p) => ("--osim", p),
    };
    let origin = source_path.display().to_string();
    let subject = match properties {
        PropertySource::CeinmsSubject(_) => read_ceinms_subject(&read(source_path)?, &origin),
        PropertySource::Osim(_) => read_osim_muscles(&read(source_path)?, &origin),
    }
    .map_err(anyhow::Error::msg)?;
    let sweep = |p: &std::path::Path| {
        SweepTable::parse(&read(p)?, &p.display().to_string()).map_err(anyhow::Error::msg)
    };
    let units: Vec<emgpipe_model::Muscle> = if muscles.is_empty() {
        emgpipe_model::Muscle::KNOWN.to_vec()
    } else {
        muscles
            .iter()
            .map(|m| {
                emgpipe_model::Muscle::from_name(m)
                    .ok_or_else(|| anyhow::anyhow!("--muscles: unknown muscle {m:?}"))
            })
            .collect::<Result<_>>()?
    };
    let (set, reports) = nominal_from_ceinms(
        name,
        &subject,
        side,
        &units,
        &sweep(knee_hip)?,
        &sweep(knee_ankle)?,
        *degree,
    )
    .map_err(anyhow::Error::msg)?;
    // Every argument, so that the line remakes the file.
    let mut made_by = format!(
        "emgpipe nominal {source_flag} {} --knee-hip-sweep {} --knee-ankle-sweep {} --side {side} --degree {degree} --name {name}",
        source_path.display(),
        knee_hip.display(),
        knee_ankle.display(),
    );
    if !muscles.is_empty() {
        made_by += &format!(" --muscles {}", muscles.join(","));
    }
    let mut text = format!("# Made by: {made_by} --out {}\n", out.display());
    text.push_str("# Fit RMS over each sweep (length / knee moment arm, mm):\n");
    for r in &reports {
        text.push_str(&format!(
            "#   {}: {:.2} / {:.2}\n",
            r.muscle.name(),
            1e3 * r.length_rms_m,
            1e3 * r.moment_arm_rms_m
        ));
        println!(
            "{:<28} length RMS {:.2} mm, moment arm RMS {:.2} mm",
            r.muscle.name(),
            1e3 * r.length_rms_m,
            1e3 * r.moment_arm_rms_m
        );
    }
    text.push_str(&toml::to_string(&set).context("writing the set as TOML")?);
    emgpipe_model::ParameterSet::from_toml(&text, &out.display().to_string())
        .map_err(anyhow::Error::msg)?;
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "nominal parameter set with {} units: {}",
        set.muscle.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
