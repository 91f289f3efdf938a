//! The calibration protocol of paper 000 Table 1 (and the MVC trials normalization needs),
//! and the quasi-static knee motion of each trial.

use serde::{Deserialize, Serialize};

/// Exoskeleton stiffness for each pair of trials of one task, paper 000 Table 1 [N·m/rad].
pub const TABLE1_STIFFNESS_NM_PER_RAD: [f64; 10] =
    [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 100.0, 150.0, 200.0];

/// The tasks of paper 000's Table 1 protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Standing, exoskeleton equilibrium 0°, flexing the knee (trials 1–20).
    Flexion,
    /// Seated, equilibrium 90°, extending the knee (trials 21–40).
    Extension,
    /// Isometric maximum voluntary contraction of the extensors (seated, against the lock).
    MvcExtension,
    /// Isometric maximum voluntary contraction of the flexors (standing, against the lock).
    MvcFlexion,
}

impl Task {
    /// The task's name in the manifest.
    pub fn name(self) -> &'static str {
        match self {
            Task::Flexion => "flexion",
            Task::Extension => "extension",
            Task::MvcExtension => "mvc_extension",
            Task::MvcFlexion => "mvc_flexion",
        }
    }

    /// `standing` or `seated`.
    pub fn posture(self) -> &'static str {
        match self {
            Task::Flexion | Task::MvcFlexion => "standing",
            Task::Extension | Task::MvcExtension => "seated",
        }
    }

    /// Knee angle at which the shank hangs vertically in this posture (the zero of Eq. 13's sine).
    pub fn shank_vertical_knee_angle_rad(self) -> f64 {
        match self {
            Task::Flexion | Task::MvcFlexion => 0.0,
            Task::Extension | Task::MvcExtension => std::f64::consts::FRAC_PI_2,
        }
    }

    /// An isometric maximum voluntary contraction.
    pub fn is_mvc(self) -> bool {
        matches!(self, Task::MvcExtension | Task::MvcFlexion)
    }
}

/// One trial of the protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialSpec {
    /// The trial's id.
    pub id: String,
    /// Table 1 number (1–40); `None` for MVC trials.
    pub number: Option<i32>,
    /// What the subject does.
    pub task: Task,
    /// The exoskeleton's equilibrium angle [rad].
    pub exo_equilibrium_rad: f64,
    /// The exoskeleton's stiffness [N·m/rad].
    pub exo_stiffness_nm_per_rad: f64,
}

impl TrialSpec {
    /// `calibration` for even Table 1 trials, `validation` for odd ones (paper 000 §3.1),
    /// `normalization` for MVC trials.
    pub fn role(&self) -> &'static str {
        match self.number {
            Some(n) if n % 2 == 0 => "calibration",
            Some(_) => "validation",
            None => "normalization",
        }
    }
}

/// The 40 trials of Table 1 followed by one MVC trial per muscle group.
pub fn table1_trials() -> Vec<TrialSpec> {
    let mut trials = Vec::with_capacity(42);
    for (task, first, equilibrium_deg) in [(Task::Flexion, 1, 0.0_f64), (Task::Extension, 21, 90.0)]
    {
        for k in 0..20 {
            let number = first + k;
            trials.push(TrialSpec {
                id: format!("T{number:02}"),
                number: Some(number),
                task,
                exo_equilibrium_rad: equilibrium_deg.to_radians(),
                exo_stiffness_nm_per_rad: TABLE1_STIFFNESS_NM_PER_RAD[(k / 2) as usize],
            });
        }
    }
    for (task, id, angle_deg) in [
        (Task::MvcExtension, "MVC_EXT", 60.0_f64),
        (Task::MvcFlexion, "MVC_FLEX", 30.0),
    ] {
        trials.push(TrialSpec {
            id: id.to_string(),
            number: None,
            task,
            exo_equilibrium_rad: angle_deg.to_radians(),
            exo_stiffness_nm_per_rad: 0.0,
        });
    }
    trials
}

/// A smooth knee trajectory: rest, a minimum-jerk excursion to a peak angle, a hold, a
/// minimum-jerk return, rest; plus a slow, small postural sway that starts from rest.
#[derive(Debug, Clone, PartialEq)]
pub struct KneeMotion {
    /// Angle at rest [rad].
    pub start_rad: f64,
    /// Angle at the hold [rad].
    pub peak_rad: f64,
    /// Rest before and after the excursion [s].
    pub rest_s: f64,
    /// Duration of each minimum-jerk move [s].
    pub move_s: f64,
    /// Hold at the peak [s].
    pub hold_s: f64,
    /// (amplitude rad, frequency Hz, phase rad) of the sway components.
    pub sway: Vec<(f64, f64, f64)>,
}

impl KneeMotion {
    /// The trial's duration [s].
    pub fn duration_s(&self) -> f64 {
        2.0 * self.rest_s + 2.0 * self.move_s + self.hold_s
    }

    /// Angle, velocity and acceleration at time `t`.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let span = self.peak_rad - self.start_rad;
        let up = self.rest_s;
        let down = self.rest_s + self.move_s + self.hold_s;
        let (mut q, mut v, mut a) = if t < up {
            (self.start_rad, 0.0, 0.0)
        } else if t < up + self.move_s {
            minimum_jerk(self.start_rad, span, (t - up) / self.move_s, self.move_s)
        } else if t < down {
            (self.peak_rad, 0.0, 0.0)
        } else if t < down + self.move_s {
            minimum_jerk(self.peak_rad, -span, (t - down) / self.move_s, self.move_s)
        } else {
            (self.start_rad, 0.0, 0.0)
        };
        // Sway enters through the window w(t) = 1 − exp(−(t/τ)⁴), whose value and first two
        // derivatives vanish at t = 0, so the trial starts at rest in angle, velocity and
        // acceleration.
        let tau = self.rest_s.max(0.2);
        let x = t / tau;
        let e = (-x.powi(4)).exp();
        let w = 1.0 - e;
        let dw = 4.0 * x.powi(3) / tau * e;
        let ddw = e * (12.0 * x * x - 16.0 * x.powi(6)) / (tau * tau);
        for &(amplitude, frequency, phase) in &self.sway {
            let omega = 2.0 * std::f64::consts::PI * frequency;
            let s = amplitude * (omega * t + phase).sin();
            let ds = amplitude * omega * (omega * t + phase).cos();
            let dds = -omega * omega * s;
            q += w * s;
            v += dw * s + w * ds;
            a += ddw * s + 2.0 * dw * ds + w * dds;
        }
        (q, v, a)
    }
}

/// Minimum-jerk transition (Flash & Hogan 1985) from `start` by `span` at normalized time `s`.
fn minimum_jerk(start: f64, span: f64, s: f64, duration: f64) -> (f64, f64, f64) {
    let s2 = s * s;
    let s3 = s2 * s;
    let position = start + span * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2);
    let velocity = span * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2) / duration;
    let acceleration = span * (60.0 * s - 180.0 * s2 + 120.0 * s3) / (duration * duration);
    (position, velocity, acceleration)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_has_forty_trials_in_pairs_plus_two_mvc() {
        let trials = table1_trials();
        assert_eq!(trials.len(), 42);
        assert_eq!(
            trials.iter().filter(|t| t.task == Task::Flexion).count(),
            20
        );
        assert_eq!(
            trials.iter().filter(|t| t.task == Task::Extension).count(),
            20
        );
        let t15 = &trials[14];
        assert_eq!(
            (t15.number, t15.exo_stiffness_nm_per_rad),
            (Some(15), 100.0)
        );
        assert_eq!(trials[15].exo_stiffness_nm_per_rad, 100.0);
        assert_eq!(trials[39].exo_stiffness_nm_per_rad, 200.0);
        assert!((trials[20].exo_equilibrium_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(trials[1].role(), "calibration");
        assert_eq!(trials[0].role(), "validation");
    }

    #[test]
    fn motion_derivatives_match_finite_differences() {
        let motion = KneeMotion {
            start_rad: 0.05,
            peak_rad: 1.1,
            rest_s: 1.0,
            move_s: 2.5,
            hold_s: 1.0,
            sway: vec![(0.003, 0.7, 0.4), (0.002, 1.3, 2.0)],
        };
        let h = 1e-5;
        for k in 0..80 {
            let t = 0.05 + k as f64 * 0.1;
            let (_, v, a) = motion.at(t);
            let (qp, vp, _) = motion.at(t + h);
            let (qm, vm, _) = motion.at(t - h);
            assert!((v - (qp - qm) / (2.0 * h)).abs() < 1e-6, "velocity at {t}");
            assert!(
                (a - (vp - vm) / (2.0 * h)).abs() < 1e-5,
                "acceleration at {t}"
            );
        }
        assert_eq!(motion.at(0.0), (0.05, 0.0, 0.0));
    }
}
