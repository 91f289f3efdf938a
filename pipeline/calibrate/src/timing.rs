//! What happens to an envelope between the conditioned table and Eq. 1: the electromechanical
//! delay and the optional activation dynamics; and the calibration samples built from a trial's
//! full-rate columns. Validation builds its model inputs with the same functions, so a held-out
//! trial sees exactly the delay and dynamics its subject was calibrated with.

use emgpipe_model::{
    GeometryExtension, GeometryOffset, LengthPolynomial, MeasuredGeometry, Muscle, SecondJoint,
};

use crate::config::ActivationDynamics;
use crate::problem::CalibrationSamples;

/// One conditioned trial's columns at their full rate, the EMG of the model's units in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialInputs {
    /// The manifest's trial id.
    pub trial_id: String,
    /// Sample times [s].
    pub time_s: Vec<f64>,
    /// Knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// τ̂_h, the measured human torque [N·m].
    pub human_torque_nm: Vec<f64>,
    /// Samples filled by interpolation (left out of the residuals).
    pub interpolated: Vec<bool>,
    /// The analysis window's rows (the rest, a prefix, is envelope history: it feeds the delay
    /// and the activation dynamics, and is never fitted or scored). Empty: every row.
    pub in_window: Vec<bool>,
    /// Second-joint angles, indexed by [`SecondJoint::index`]; `None` where the trial has none.
    pub second_joint_rad: [Option<Vec<f64>>; 2],
    /// Their angular velocities; `None` where the trial has none (the second joint's part of
    /// the fiber velocity is then 0).
    pub second_joint_velocity_rad_per_s: [Option<Vec<f64>>; 2],
    /// One envelope per unit, in the model's unit order.
    pub emg: Vec<Vec<f64>>,
    /// Per unit (model order; empty for none): its length and knee moment arm where the
    /// dataset provides them (OpenSim MuscleAnalysis through the conditioned table).
    pub measured_geometry: Vec<Option<MeasuredGeometry>>,
    /// Weight of the trial's residuals.
    pub weight: f64,
}

/// How one unit's geometry goes beyond Eq. 6's calibrated quadratic C0 + C1·θ + C2·θ².
///
/// - Without measured geometry: the fixed multi-joint terms of `extension`.
/// - With it (a trial that carries l_mt(t), r(t)): the offset is the measured value minus the
///   nominal quadratic, so the model's length is `l_mt(t) + ΔC0 + ΔC1·θ + ΔC2·θ²` with Δ the
///   calibrated change from nominal, and equals OpenSim's frame by frame at nominal. C0–C2
///   keep their meaning as the calibrated parameters of §3.1; `extension` is not used (the
///   measurement already holds the second joint's part).
///
/// The velocity follows the length: the fiber velocity of Eq. 2 uses dl_mt/dt = r·dθ/dt plus
/// the part the knee does not explain, ∂l_mt/∂φ·dφ/dt from the extension's terms, or the
/// measured dl_mt/dt − r_measured·dθ/dt.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitGeometry {
    /// The fixed multi-joint terms of Eq. 6.
    pub extension: GeometryExtension,
    /// The nominal C0–C2, the reference of measured geometry.
    pub nominal_knee: LengthPolynomial,
}

impl UnitGeometry {
    /// Each unit's geometry in `set` for `muscles` (the paper's form for a unit the set lacks).
    pub fn of(set: &emgpipe_model::ParameterSet, muscles: &[Muscle]) -> Vec<UnitGeometry> {
        muscles
            .iter()
            .map(|&m| match set.record(m) {
                Some(r) => UnitGeometry {
                    extension: r.geometry.clone(),
                    nominal_knee: LengthPolynomial {
                        c0_m: r.length_c0_m,
                        c1_m_per_rad: r.length_c1_m_per_rad,
                        c2_m_per_rad2: r.length_c2_m_per_rad2,
                    },
                },
                None => UnitGeometry {
                    extension: GeometryExtension::default(),
                    nominal_knee: LengthPolynomial {
                        c0_m: 0.0,
                        c1_m_per_rad: 0.0,
                        c2_m_per_rad2: 0.0,
                    },
                },
            })
            .collect()
    }
}

impl TrialInputs {
    /// The clock's rate from its first and last time stamps.
    pub fn rate_hz(&self) -> f64 {
        let n = self.time_s.len();
        if n < 2 {
            return f64::NAN;
        }
        (n - 1) as f64 / (self.time_s[n - 1] - self.time_s[0])
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// The rows of the analysis window: from the first row in it to the end (history rows are
    /// a prefix).
    pub fn window(&self) -> std::ops::Range<usize> {
        let start =
            self.in_window
                .iter()
                .position(|w| *w)
                .unwrap_or(if self.in_window.is_empty() {
                    0
                } else {
                    self.len()
                });
        start..self.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }
}

/// `e(t − d)` on the same uniform clock (rate `rate_hz`), by linear interpolation between
/// samples; NaN where `t − d` falls before the first sample. A NaN neighbour gives NaN.
pub fn delayed(envelope: &[f64], rate_hz: f64, delay_s: f64) -> Vec<f64> {
    let shift = delay_s * rate_hz;
    if shift == 0.0 {
        return envelope.to_vec();
    }
    let whole = shift.floor();
    let fraction = shift - whole;
    let whole = whole as usize;
    (0..envelope.len())
        .map(|i| {
            if i < whole + usize::from(fraction > 0.0) {
                return f64::NAN;
            }
            let at = i - whole;
            if fraction == 0.0 {
                envelope[at]
            } else {
                // Between samples at − 1 and at: (1 − f)·e[at] + f·e[at − 1].
                (1.0 - fraction) * envelope[at] + fraction * envelope[at - 1]
            }
        })
        .collect()
}

/// Runs the activation dynamics over one envelope on a clock of `rate_hz`. A missing (NaN)
/// sample gives NaN and restarts the filter at the next valid one in its steady state there.
pub fn activation(envelope: &[f64], dynamics: &ActivationDynamics, rate_hz: f64) -> Vec<f64> {
    // Poles on this clock; a zero-pole filter is the identity.
    let poles = match *dynamics {
        ActivationDynamics::None => return envelope.to_vec(),
        ActivationDynamics::SecondOrder {
            c1,
            c2,
            rate_hz: reference,
        } => {
            // Lloyd & Besier 2003: poles at −c1, −c2 of the reference clock; the same
            // continuous-time poles here are (−c)^(reference / rate).
            let ratio = reference / rate_hz;
            [(-c1).powf(ratio), (-c2).powf(ratio)]
        }
        ActivationDynamics::FirstOrder { time_constant_s } => {
            [(-1.0 / (time_constant_s * rate_hz)).exp(), 0.0]
        }
    };
    // u(t) = α·e(t) + (p1 + p2)·u(t−1) − p1·p2·u(t−2), α = (1 − p1)(1 − p2): unit gain.
    let (b1, b2) = (poles[0] + poles[1], -poles[0] * poles[1]);
    let gain = (1.0 - poles[0]) * (1.0 - poles[1]);
    let mut out = Vec::with_capacity(envelope.len());
    let (mut u1, mut u2) = (f64::NAN, f64::NAN);
    for &e in envelope {
        if !e.is_finite() {
            out.push(f64::NAN);
            u1 = f64::NAN;
            continue;
        }
        if !u1.is_finite() {
            (u1, u2) = (e, e); // steady state at the first valid sample
        }
        let u = gain * e + b1 * u1 + b2 * u2;
        out.push(u);
        (u2, u1) = (u1, u);
    }
    out
}

/// The model's inputs for one trial under a delay and activation dynamics: one processed
/// envelope per unit, on the trial's clock.
pub fn model_excitations(
    trial: &TrialInputs,
    delay_s: f64,
    dynamics: &ActivationDynamics,
) -> Vec<Vec<f64>> {
    let rate = trial.rate_hz();
    trial
        .emg
        .iter()
        .map(|e| activation(&delayed(e, rate, delay_s), dynamics, rate))
        .collect()
}

fn measured(trial: &TrialInputs, unit: usize) -> Option<&MeasuredGeometry> {
    trial.measured_geometry.get(unit).and_then(Option::as_ref)
}

/// The geometry offsets of every unit at sample `i` (empty when no unit has multi-joint
/// terms or measured geometry: the paper's form). A unit whose second joint the trial lacks is
/// evaluated with that angle at 0.
pub fn offsets_at(trial: &TrialInputs, geometry: &[UnitGeometry], i: usize) -> Vec<GeometryOffset> {
    if geometry.iter().all(|g| g.extension.is_empty())
        && trial.measured_geometry.iter().all(Option::is_none)
    {
        return Vec::new();
    }
    let theta = trial.knee_angle_rad[i];
    let theta_dot = trial.knee_velocity_rad_per_s.get(i).copied().unwrap_or(0.0);
    geometry
        .iter()
        .enumerate()
        .map(|(unit, g)| {
            if let Some(m) = measured(trial, unit) {
                let moment_arm = m.knee_moment_arm_m[i];
                return GeometryOffset {
                    length_m: m.mtu_length_m[i] - g.nominal_knee.length_m(theta),
                    moment_arm_m: moment_arm - g.nominal_knee.moment_arm_m(theta),
                    length_rate_m_per_s: m
                        .mtu_velocity_m_per_s
                        .get(i)
                        .map_or(0.0, |v| v - moment_arm * theta_dot),
                };
            }
            let at = |series: &[Option<Vec<f64>>; 2]| {
                g.extension
                    .joint
                    .and_then(|j| series[j.index()].as_ref())
                    .map_or(0.0, |values| values[i])
            };
            g.extension.offset_moving(
                theta,
                at(&trial.second_joint_rad),
                at(&trial.second_joint_velocity_rad_per_s),
            )
        })
        .collect()
}

/// Whether each unit takes its geometry from one source in all of a subject's trials: measured
/// (MuscleAnalysis) in every trial or in none. A mix would calibrate one unit against two
/// different geometries.
pub fn check_geometry_sources(trials: &[TrialInputs], muscles: &[Muscle]) -> Result<(), String> {
    for (unit, m) in muscles.iter().enumerate() {
        let with: Vec<&str> = trials
            .iter()
            .filter(|t| measured(t, unit).is_some())
            .map(|t| t.trial_id.as_str())
            .collect();
        if !with.is_empty() && with.len() != trials.len() {
            let without: Vec<&str> = trials
                .iter()
                .filter(|t| measured(t, unit).is_none())
                .map(|t| t.trial_id.as_str())
                .collect();
            return Err(format!(
                "{}: measured musculotendon geometry in trials {with:?} but not in {without:?}; give every trial of the subject its MuscleAnalysis files, or none",
                m.name()
            ));
        }
    }
    Ok(())
}

/// Whether every second joint that `geometry` needs is in the trial (else the error to report).
pub fn check_second_joints(
    trial: &TrialInputs,
    muscles: &[Muscle],
    geometry: &[UnitGeometry],
) -> Result<(), String> {
    for (unit, (m, g)) in muscles.iter().zip(geometry).enumerate() {
        if measured(trial, unit).is_some() {
            continue;
        }
        if let Some(joint) = g.extension.joint {
            if trial.second_joint_rad[joint.index()].is_none() {
                return Err(format!(
                    "{}: {}'s geometry needs the {} angle ({}_rad is null); add it to the manifest, or use a nominal set without multi-joint terms",
                    trial.trial_id,
                    m.name(),
                    joint.name(),
                    joint.name()
                ));
            }
        }
    }
    Ok(())
}

/// Appends `trial`'s usable rows (in the analysis window, not interpolated, every input
/// finite), every `decimate`-th row, to `samples`. `keep` restricts them to a range of row
/// indices (cross-validation folds). Returns the number of window rows dropped for a missing
/// input (the delay's first rows among them, where the trial has no history to cover it).
pub fn append_samples(
    samples: &mut CalibrationSamples,
    trial: &TrialInputs,
    trial_index: u32,
    excitations: &[Vec<f64>],
    geometry: &[UnitGeometry],
    decimate: usize,
    keep: Option<std::ops::Range<usize>>,
) -> usize {
    let window = trial.window();
    let range = keep.map_or(window.clone(), |r| {
        r.start.max(window.start)..r.end.min(window.end)
    });
    let mut dropped = 0;
    let mut u = vec![0.0; excitations.len()];
    for i in (0..trial.len()).step_by(decimate.max(1)) {
        if !range.contains(&i) {
            continue;
        }
        for (m, e) in excitations.iter().enumerate() {
            u[m] = e[i];
        }
        let usable = !trial.interpolated[i]
            && trial.knee_angle_rad[i].is_finite()
            && trial.knee_velocity_rad_per_s[i].is_finite()
            && trial.human_torque_nm[i].is_finite()
            && u.iter().all(|v| v.is_finite())
            && geometry
                .iter()
                .enumerate()
                .all(|(unit, g)| match measured(trial, unit) {
                    Some(m) => {
                        m.mtu_length_m[i].is_finite()
                            && m.knee_moment_arm_m[i].is_finite()
                            && m.mtu_velocity_m_per_s.get(i).is_none_or(|v| v.is_finite())
                    }
                    None => g.extension.joint.is_none_or(|j| {
                        [
                            &trial.second_joint_rad,
                            &trial.second_joint_velocity_rad_per_s,
                        ]
                        .iter()
                        .all(|series| series[j.index()].as_ref().is_none_or(|a| a[i].is_finite()))
                    }),
                });
        if !usable {
            dropped += 1;
            continue;
        }
        samples.push(
            &u,
            &offsets_at(trial, geometry, i),
            trial.knee_angle_rad[i],
            trial.knee_velocity_rad_per_s[i],
            trial.human_torque_nm[i],
            trial.weight,
            trial_index,
        );
    }
    dropped
}

/// The second joints in a fixed order, for table columns `<name>_rad`.
pub fn second_joint_columns() -> [(SecondJoint, String); 2] {
    SecondJoint::ALL.map(|j| (j, format!("{}_rad", j.name())))
}

/// Their velocity columns, `<name>_velocity_rad_per_s`.
pub fn second_joint_velocity_columns() -> [(SecondJoint, String); 2] {
    SecondJoint::ALL.map(|j| (j, format!("{}_velocity_rad_per_s", j.name())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_whole_sample_delay_shifts_and_a_fraction_interpolates() {
        let e: Vec<f64> = (0..10).map(|i| i as f64 * i as f64).collect();
        let d = delayed(&e, 100.0, 0.02);
        assert!(d[0].is_nan() && d[1].is_nan());
        assert_eq!(&d[2..], &e[..8]);
        let h = delayed(&e, 100.0, 0.015);
        assert!(h[1].is_nan());
        // e at t − 1.5 samples: halfway between e[i−2] and e[i−1].
        for i in 2..10 {
            assert!((h[i] - 0.5 * (e[i - 1] + e[i - 2])).abs() < 1e-12);
        }
        assert_eq!(delayed(&e, 100.0, 0.0), e);
    }

    #[test]
    fn activation_filters_have_unit_gain_and_their_time_constant() {
        let step: Vec<f64> = (0..4000).map(|i| if i < 100 { 0.0 } else { 0.5 }).collect();
        let first = activation(
            &step,
            &ActivationDynamics::FirstOrder {
                time_constant_s: 0.05,
            },
            1000.0,
        );
        // One time constant after the step: 1 − e⁻¹ of the way.
        let at = first[100 + 50 - 1];
        assert!((at / 0.5 - (1.0 - (-1.0f64).exp())).abs() < 1e-3, "{at}");
        assert!((first[3999] - 0.5).abs() < 1e-12);
        // The Lloyd & Besier filter at its reference rate: the recursion of their Eq. 2–3.
        let (c1, c2) = (-0.5, -0.4);
        let second = activation(
            &step,
            &ActivationDynamics::SecondOrder {
                c1,
                c2,
                rate_hz: 100.0,
            },
            100.0,
        );
        let (b1, b2) = (c1 + c2, c1 * c2);
        let alpha = 1.0 + b1 + b2;
        let mut u = [0.0f64; 2];
        for (i, &e) in step.iter().enumerate() {
            let next = alpha * e - b1 * u[0] - b2 * u[1];
            assert!((second[i] - next).abs() < 1e-12, "sample {i}");
            u = [next, u[0]];
        }
        // The same filter on a 1 kHz clock keeps its continuous-time response.
        let fast_step: Vec<f64> = (0..40000)
            .map(|i| if i < 1000 { 0.0 } else { 0.5 })
            .collect();
        let fast = activation(
            &fast_step,
            &ActivationDynamics::SecondOrder {
                c1,
                c2,
                rate_hz: 100.0,
            },
            1000.0,
        );
        // Tail of the step response: the dominant pole −c1 = 0.5 per 10 ms on both clocks.
        for k in [30usize, 40] {
            let slow = (0.5 - second[100 + k + 1]) / (0.5 - second[100 + k]);
            let quick = (0.5 - fast[1000 + 10 * (k + 1)]) / (0.5 - fast[1000 + 10 * k]);
            assert!(
                (slow - 0.5).abs() < 1e-2 && (quick - 0.5).abs() < 1e-2,
                "{slow} {quick}"
            );
        }
        assert_eq!(activation(&step, &ActivationDynamics::None, 100.0), step);
    }

    fn trial(id: &str, measured: bool) -> TrialInputs {
        TrialInputs {
            trial_id: id.into(),
            time_s: vec![0.0, 0.01],
            knee_angle_rad: vec![0.5, 0.6],
            knee_velocity_rad_per_s: vec![1.0, 2.0],
            measured_geometry: vec![
                None,
                measured.then(|| MeasuredGeometry {
                    mtu_length_m: vec![0.40, 0.41],
                    mtu_velocity_m_per_s: vec![0.2, 0.3],
                    knee_moment_arm_m: vec![0.045, 0.044],
                }),
            ],
            ..TrialInputs::default()
        }
    }

    #[test]
    fn measured_geometry_replaces_the_extension_and_one_source_per_unit_is_enforced() {
        let knee = LengthPolynomial {
            c0_m: 0.38,
            c1_m_per_rad: 0.05,
            c2_m_per_rad2: -0.01,
        };
        let hip_term = GeometryExtension {
            joint: Some(SecondJoint::HipFlexion),
            terms: vec![emgpipe_model::PolynomialTerm {
                knee_power: 1,
                joint_power: 1,
                coefficient: 0.02,
            }],
        };
        let geometry = vec![
            UnitGeometry {
                extension: GeometryExtension::default(),
                nominal_knee: knee,
            },
            UnitGeometry {
                extension: hip_term,
                nominal_knee: knee,
            },
        ];
        let t = trial("a", true);
        let o = offsets_at(&t, &geometry, 1);
        assert_eq!(o[0], GeometryOffset::NONE);
        // Measured minus the nominal quadratic; the hip term is not added (and the trial
        // needs no hip angle).
        assert_eq!(o[1].length_m, 0.41 - knee.length_m(0.6));
        assert_eq!(o[1].moment_arm_m, 0.044 - knee.moment_arm_m(0.6));
        // What the knee's motion does not explain of the measured dl_mt/dt.
        assert_eq!(o[1].length_rate_m_per_s, 0.3 - 0.044 * 2.0);
        let muscles = [Muscle::VastusLateralis, Muscle::RectusFemoris];
        check_second_joints(&t, &muscles, &geometry).unwrap();
        let without = trial("b", false);
        assert!(check_second_joints(&without, &muscles, &geometry)
            .unwrap_err()
            .contains("hip_flexion"));
        check_geometry_sources(&[t.clone(), trial("c", true)], &muscles).unwrap();
        let e = check_geometry_sources(&[t, without], &muscles).unwrap_err();
        assert!(
            e.contains("rectus_femoris") && e.contains("[\"a\"]") && e.contains("[\"b\"]"),
            "{e}"
        );
    }
}
