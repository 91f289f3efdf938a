//! Consistency of a subject's calibration inputs with each other, checked before any fit: the
//! mistakes that still give a number (a nominal set of another model, a flipped sign) are
//! refused with the unit, trial and value, and the manifest field to fix.
//!
//! - **Knee angle range.** More than a tenth of a trial's window outside −20…160° of flexion is
//!   not a knee: a flexion-negative coordinate read with sign +1 (OpenSim's `knee_angle_r`).
//! - **Moment-arm sign.** With measured geometry (MuscleAnalysis), this project's r = ∂l_mt/∂θ
//!   must agree with the lengths themselves: the rate dl_mt/dt of the measured lengths and
//!   r·dθ/dt correlate positively for a unit whose length the knee moves. Eq. 9 takes
//!   magnitudes, so a flipped `moment_arm_sign` would otherwise fit to the same NRMSE.
//! - **Fibre length at the nominal parameters.** Over the window, l_m / l_o at the nominal set
//!   (rigid tendon: l_mt − l_s along the tendon) must have its median within 0.3–1.7, well
//!   around the physiological 0.5–1.5 (gait2392's own semimembranosus sits at 0.40 over the
//!   Table 1 protocol's knee angles, so the physiological range itself would refuse a
//!   consistent set): outside, the lengths and the nominal set are not of one model
//!   (MuscleAnalysis lengths of a child with an adult's tendon slack lengths leave the fibre
//!   slack), or the slack length is wrong.
//! - **Torque sign.** The nominal model's torque (no delay, no activation dynamics), though
//!   uncalibrated, follows the measured one's sign: a correlation below −0.3 over the
//!   calibration trials is a flipped moment or knee sign.

use emgpipe_model::{KneeModel, Muscle};

use crate::timing::{model_excitations, offsets_at, TrialInputs, UnitGeometry};

/// The knee flexion range a knee can have [deg].
pub const KNEE_RANGE_DEG: (f64, f64) = (-20.0, 160.0);
/// The range of the median normalised fibre length at the nominal parameters.
pub const FIBRE_LENGTH_RANGE: (f64, f64) = (0.3, 1.7);
/// The nominal torque's correlation with the measured torque below which the signs are
/// taken to disagree.
pub const MIN_NOMINAL_CORRELATION: f64 = -0.3;

fn pearson(pairs: &[(f64, f64)]) -> f64 {
    let n = pairs.len() as f64;
    if pairs.len() < 3 {
        return f64::NAN;
    }
    let (ma, mb) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Checks one subject's calibration trials against each other and against `nominal`; the
/// error names the check, the trial or unit, the value, and the manifest field to look at.
pub fn check_calibration_inputs(
    trials: &[TrialInputs],
    muscles: &[Muscle],
    geometry: &[UnitGeometry],
    nominal: &KneeModel,
) -> Result<(), String> {
    for t in trials {
        let window = t.window();
        let knee_deg: Vec<f64> = t.knee_angle_rad[window]
            .iter()
            .filter(|q| q.is_finite())
            .map(|q| q.to_degrees())
            .collect();
        let (low, high) = KNEE_RANGE_DEG;
        let outside = knee_deg.iter().filter(|q| **q < low || **q > high).count();
        if !knee_deg.is_empty() && outside * 10 > knee_deg.len() {
            let (min, max) = knee_deg
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
                    (a.min(*q), b.max(*q))
                });
            return Err(format!(
                "trial {}: the knee angle spans {min:.1}…{max:.1}° and {outside} of its {} window rows lie outside {low}…{high}° of flexion: is the knee_angle column's sign right (OpenSim's knee_angle_r and knee_angle_l are negative in flexion: sign = -1.0)?",
                t.trial_id,
                knee_deg.len()
            ));
        }
    }

    // Measured geometry: the moment arm against the lengths' own rate, unit by unit.
    let mut flipped = Vec::new();
    let mut agreeing = 0;
    for (u, m) in muscles.iter().enumerate() {
        let mut pairs = Vec::new();
        for t in trials {
            let Some(g) = t.measured_geometry.get(u).and_then(Option::as_ref) else {
                continue;
            };
            if g.mtu_velocity_m_per_s.is_empty() {
                continue;
            }
            for i in t.window() {
                let predicted = g.knee_moment_arm_m[i] * t.knee_velocity_rad_per_s[i];
                let measured = g.mtu_velocity_m_per_s[i];
                if predicted.is_finite() && measured.is_finite() {
                    pairs.push((predicted, measured));
                }
            }
        }
        let r = pearson(&pairs);
        if r.is_finite() {
            if r < 0.0 {
                flipped.push(format!("{} ({r:.2})", m.name()));
            } else {
                agreeing += 1;
            }
        }
    }
    if !flipped.is_empty() && flipped.len() > agreeing {
        return Err(format!(
            "the measured moment arms have the wrong sign for this project's r = ∂l_mt/∂θ (θ knee flexion): r·dθ/dt correlates negatively with the rate of the measured lengths for {}: set opensim.muscle_analysis.moment_arm_sign to the opposite sign",
            flipped.join(", ")
        ));
    }

    // Fibre lengths at the nominal parameters, over the windows.
    for (u, m) in muscles.iter().enumerate() {
        let Some(unit) = nominal.units.get(u) else {
            continue;
        };
        let mut ratios = Vec::new();
        let mut first_trial = None;
        for t in trials {
            for i in t.window() {
                let (q, qd) = (t.knee_angle_rad[i], t.knee_velocity_rad_per_s[i]);
                if !(q.is_finite() && qd.is_finite()) {
                    continue;
                }
                let offset = offsets_at(t, geometry, i)
                    .get(u)
                    .copied()
                    .unwrap_or(emgpipe_model::GeometryOffset::NONE);
                let state = unit.evaluate_at(&nominal.options, 0.0, q, qd, offset);
                let ratio = state.fiber_length_m / unit.parameters.optimal_fiber_length_m;
                if ratio.is_finite() {
                    ratios.push(ratio);
                    first_trial.get_or_insert(t.trial_id.as_str());
                }
            }
        }
        let mid = median(ratios.clone());
        let (low, high) = FIBRE_LENGTH_RANGE;
        if mid.is_finite() && !(low..=high).contains(&mid) {
            let lengths: Vec<f64> = trials
                .iter()
                .flat_map(|t| {
                    t.window().filter_map(move |i| {
                        let g = t.measured_geometry.get(u).and_then(Option::as_ref);
                        g.map(|g| g.mtu_length_m[i])
                    })
                })
                .filter(|l| l.is_finite())
                .collect();
            let length_note = if lengths.is_empty() {
                String::new()
            } else {
                format!(
                    " against a measured l_mt of median {:.4} m",
                    median(lengths)
                )
            };
            return Err(format!(
                "{}: its normalised fibre length at the nominal parameters has median {mid:.2} over the calibration trials (from {}), outside {low}–{high} l_o: the nominal set (tendon slack length {:.4} m, optimal fibre length {:.4} m){length_note} and the geometry are not of one model; give a nominal set made from the same model as the lengths (emgpipe nominal), or check the tendon slack length",
                m.name(),
                first_trial.unwrap_or("?"),
                unit.tendon_slack_length_m,
                unit.parameters.optimal_fiber_length_m
            ));
        }
    }

    // The nominal torque's sign against the measured torque's.
    let mut pairs = Vec::new();
    for t in trials {
        let excitations = model_excitations(t, 0.0, &crate::config::ActivationDynamics::None);
        let mut u = vec![0.0; muscles.len()];
        for i in t.window() {
            for (k, e) in excitations.iter().enumerate() {
                u[k] = e[i];
            }
            let (q, qd, tau) = (
                t.knee_angle_rad[i],
                t.knee_velocity_rad_per_s[i],
                t.human_torque_nm[i],
            );
            if !(q.is_finite()
                && qd.is_finite()
                && tau.is_finite()
                && u.iter().all(|v| v.is_finite()))
            {
                continue;
            }
            let state = nominal.evaluate_with_offsets(&u, q, qd, &offsets_at(t, geometry, i));
            pairs.push((state.torque_nm, tau));
        }
    }
    let r = pearson(&pairs);
    if r < MIN_NOMINAL_CORRELATION {
        return Err(format!(
            "the nominal model's torque correlates {r:.2} with the measured torque over the calibration trials: a flipped sign, most likely of the knee moment (knee_moment_sign: the model's torque is flexion positive; OpenSim's knee_angle_*_moment is extension positive, sign = -1.0) or of the knee angle"
        ));
    }
    Ok(())
}
