//! Replay: the controllers of paper 000 (tele-impedance, §5–6) against the human + series-elastic
//! exoskeleton plant of Eq. 17–18, with baselines, at the 1 kHz controller rate.
//!
//! The pure core: [`plant::SeaKnee`] (Eq. 18, with the gravity sign read for a flexion-positive
//! knee angle, see its docs), [`controller`] (tele-impedance Eq. 11/15/16 with its inner torque
//! loop and the CompAct-RS limits of Table 2; zero torque; torque amplification; motor off),
//! [`integrate::rk4_step`], and [`replay::replay`], which runs a [`replay::Human`] (recorded
//! τ̂_h and STI as §6.2 does, or the synthetic [`profiles::TrackingHuman`]) against a controller.
//! ```
//! use emgpipe_replay::controller::{TeleImpedance, TeleImpedanceSettings};
//! use emgpipe_replay::plant::{SeaKnee, SeaKneeParameters};
//! use emgpipe_replay::profiles::{MinimumJerk, TrackingHuman};
//! use emgpipe_replay::replay::replay;
//! let plant = SeaKnee::new(SeaKneeParameters::default());
//! let seated = 90f64.to_radians();
//! let mut human = TrackingHuman {
//!     plant,
//!     trajectory: MinimumJerk { from_rad: seated, to_rad: 0.1, start_s: 0.0, duration_s: 2.0 },
//!     stiffness_nm_per_rad: 300.0,
//!     damping_nm_s_per_rad: 30.0,
//!     sti_torque_scale_nm: 200.0,
//! };
//! let mut controller = TeleImpedance::new(TeleImpedanceSettings::default()).unwrap();
//! let series = replay(&plant, &mut controller, &mut human, [seated, 0.0, seated, 0.0], 3.0, 1000.0, 1);
//! println!("{:?}", series.summary());
//! ```
//!
//! Not yet here (issue 7): the VSwing plants and OFAC of paper 001, the Parquet outputs and
//! sweeps, `emgpipe replay`, and the report's replay figures.

pub mod controller;
pub mod integrate;
pub mod plant;
pub mod profiles;
pub mod replay;
