//! Synthetic inputs: a sit-to-stand performed by a human who tracks a minimum-jerk knee
//! trajectory and feels the exoskeleton's torque.

use crate::plant::{SeaKnee, State};
use crate::replay::{Human, HumanOutput};

/// Minimum-jerk motion from `from_rad` to `to_rad` over `duration_s` starting at `start_s`
/// (Flash & Hogan 1985): position, velocity, acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinimumJerk {
    /// Start angle [rad].
    pub from_rad: f64,
    /// End angle [rad].
    pub to_rad: f64,
    /// Start time [s].
    pub start_s: f64,
    /// Duration [s].
    pub duration_s: f64,
}

impl MinimumJerk {
    /// Angle [rad], velocity [rad/s] and acceleration [rad/s²] at time `t`.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        let s = ((t - self.start_s) / self.duration_s).clamp(0.0, 1.0);
        let d = self.to_rad - self.from_rad;
        let inside = (0.0..1.0).contains(&s) && t >= self.start_s;
        let p = self.from_rad + d * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
        if !inside {
            return (p, 0.0, 0.0);
        }
        let v = d * (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / self.duration_s;
        let a = d * (60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3)) / self.duration_s.powi(2);
        (p, v, a)
    }
}

/// A human who tracks `trajectory`: computed torque of the plant's human link (inertia, damping,
/// gravity) minus the exoskeleton torque it feels, plus PD feedback on the tracking error (a
/// simple stand-in for the CNS). The EMG-driven estimate τ̂_h is taken equal to τ_h, and the STI
/// grows with |τ_h| over `sti_torque_scale_nm` (co-contraction rising with effort).
///
/// With `weight_transfer_s > 0` a chair carries the body's weight until the motion starts: all
/// of the gravity torque until `weight_transfer_s` before the trajectory's start, then a share
/// falling linearly to none at the start (seat-off). The seated user is then relaxed (τ_h ≈ 0,
/// STI ≈ 0, so K_ref ≈ K_min, as paper 000 Fig. 15 shows at the free seated posture).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingHuman {
    /// The plant whose human link is tracked.
    pub plant: SeaKnee,
    /// The trajectory tracked.
    pub trajectory: MinimumJerk,
    /// Proportional feedback on the tracking error [N·m/rad].
    pub stiffness_nm_per_rad: f64,
    /// Derivative feedback [N·m·s/rad].
    pub damping_nm_s_per_rad: f64,
    /// STI = |τ_h| / this, capped at 1 [N·m].
    pub sti_torque_scale_nm: f64,
    /// The chair's hand-over before seat-off [s]; 0 = no chair.
    pub weight_transfer_s: f64,
}

impl TrackingHuman {
    /// The share of the gravity torque the chair carries at `t`.
    pub fn chair_share(&self, t: f64) -> f64 {
        if self.weight_transfer_s <= 0.0 {
            return 0.0;
        }
        ((self.trajectory.start_s - t) / self.weight_transfer_s).clamp(0.0, 1.0)
    }
}

impl Human for TrackingHuman {
    fn output(&mut self, time_s: f64, x: &State, spring_torque_nm: f64) -> HumanOutput {
        let (q, v, a) = self.trajectory.at(time_s);
        let p = &self.plant;
        let chair = -self.chair_share(time_s) * p.gravity_torque_nm(x[0]);
        let torque = p.human_inertia_kg_m2() * a + p.parameters.human_damping_nm_s_per_rad * v
            - p.gravity_torque_nm(x[0])
            - chair
            - spring_torque_nm
            + self.stiffness_nm_per_rad * (q - x[0])
            + self.damping_nm_s_per_rad * (v - x[1]);
        HumanOutput {
            torque_nm: torque,
            torque_estimate_nm: torque,
            stiffness_trend_index: (torque.abs() / self.sti_torque_scale_nm).min(1.0),
            environment_torque_nm: chair,
        }
    }
}
