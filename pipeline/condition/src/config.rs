//! The conditioning chain's configuration; it is written into every output's metadata.

use serde::{Deserialize, Serialize};

use emgpipe_io::check::{non_negative, positive};
use emgpipe_io::Manifest;

pub use emgpipe_filter::PadType;

/// EMG band-pass, applied zero-phase (so the effective order doubles).
///
/// Default 20–450 Hz, 4th order: SENIAM and ISEK put the useful surface-EMG band at about
/// 10/20–450/500 Hz, and De Luca et al. (2010, J. Biomech. 43:1573) found a 20 Hz corner the best
/// trade-off between motion-artifact removal and EMG power lost. Paper 000 §2.1 only says
/// "high-pass"; paper 001 §7 uses 10–500 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BandPass {
    /// Lower cutoff [Hz].
    pub low_hz: f64,
    /// Upper cutoff [Hz]; at or above Nyquist the filter becomes a high-pass at `low_hz`.
    pub high_hz: f64,
    /// Butterworth order of the prototype (the band-pass has twice as many poles).
    pub order: usize,
}

/// Mains notch at the manifest's mains frequency and the listed harmonics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notch {
    /// Quality factor Q of each notch (centre frequency over −3 dB bandwidth).
    pub quality: f64,
    /// Multiples of the mains frequency to remove (1 = fundamental).
    pub harmonics: Vec<u32>,
}

/// How the rectified EMG becomes an envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum Envelope {
    /// Zero-phase Butterworth low-pass of the rectified signal (linear envelope, paper 000
    /// §2.1).
    LowPass {
        /// Cutoff [Hz].
        cutoff_hz: f64,
        /// Butterworth order.
        order: usize,
    },
    /// Moving RMS over the last `window_samples` samples (paper 001 Eq. 45, N = 100); causal,
    /// so it lags by about half a window.
    MovingRms {
        /// N, the window [samples].
        window_samples: usize,
    },
}

/// Knee velocity and acceleration from the sampled angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum Differentiation {
    /// Zero-phase 2nd-order Butterworth low-pass at `kinematics_cutoff_hz`, then central
    /// differences (as `numpy.gradient`) for velocity and again for acceleration.
    LowPassCentral,
    /// Savitzky–Golay (`scipy.signal.savgol_filter`, `interp` edges): velocity and acceleration
    /// as the first and second derivative of one local polynomial of `polyorder` (≥ 2) over
    /// `window_s` (rounded to an odd number of samples). E.g. 0.051 s and order 3 at 1 kHz
    /// passes knee motion up to about 10 Hz.
    SavitzkyGolay {
        /// The window [s].
        window_s: f64,
        /// The local polynomial's order.
        polyorder: usize,
    },
    /// The high-gain observer of paper 001 Eq. 47 (`emgpipe_model::observer`): velocity x̂₂,
    /// with `substeps` RK4 steps per sample and the angle interpolated linearly between
    /// samples; acceleration by central differences of x̂₂. Causal, so it lags (about
    /// 1/225 + 1/1775 s ≈ 5 ms at the paper's γ = 10, ε = 0.005): the velocity the
    /// exoskeleton's controller sees, not the best offline estimate (use the zero-phase
    /// methods for calibration).
    HighGainObserver {
        /// Observer gain γ (paper 001 Eq. 47).
        gamma: f64,
        /// Observer time scale ε [s].
        epsilon: f64,
        /// RK4 steps per sample.
        substeps: usize,
    },
}

/// What each muscle's envelope is divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Normalization {
    /// Peak envelope in the subject's MVC trial of the muscle's group (falls back to the peak
    /// over all the subject's trials when the dataset has no MVC trial).
    Mvc,
    /// Highest envelope sample over all of the subject's trials.
    PeakOverTrials,
}

/// The conditioning chain's settings: every field has a default, checked by [`ConditionConfig::validate_for`] before any trial runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConditionConfig {
    /// Subtract each segment's mean before filtering (shortens the filter's start-up transient).
    /// In `EmgChain::envelopes` (the pipeline's path) segments longer than a block subtract their
    /// first block's mean instead when the band-pass blocks DC, which changes the envelopes by
    /// rounding only (`EmgChain::offsets`).
    pub remove_dc: bool,
    /// The band-pass of the raw EMG.
    pub band_pass: BandPass,
    /// Notches at the mains frequency and its harmonics, when the manifest gives the mains frequency.
    pub notch: Option<Notch>,
    /// How the rectified signal becomes an envelope.
    pub envelope: Envelope,
    /// Edge extension of the envelope low-pass at each segment's ends. `even` (mirror) by default:
    /// scipy's `odd` reflects the rectified signal about its single (noisy, often near-zero) end
    /// sample and drags the envelope to zero at every segment edge.
    pub envelope_padding: PadType,
    /// Envelope values below zero (the ringing of a low-pass after a sharp drop) are set to 0: an
    /// activation is non-negative (paper 000 Eq. 1–2).
    pub clamp_envelope_at_zero: bool,
    /// What each envelope is divided by.
    pub normalization: Normalization,
    /// Length of the window whose highest mean envelope in the MVC trial is the divisor. The
    /// peak-over-trials divisor is the single highest sample, so normalized values are in [0, 1].
    pub normalization_window_s: f64,
    /// Gaps in the encoder stream up to this long are interpolated; longer ones reject the trial.
    pub max_interpolated_gap_s: f64,
    /// Zero-phase low-pass applied to the knee angle before differentiation (`low_pass_central`).
    pub kinematics_cutoff_hz: f64,
    /// How knee velocity and acceleration are estimated.
    pub kinematics_derivative: Differentiation,
    /// J and D of Eq. 12; when both are `None` the torque is Eq. 13 (quasi-static).
    pub inertia_kg_m2: Option<f64>,
    /// D of Eq. 12 [N·m·s/rad].
    pub damping_nm_s_per_rad: Option<f64>,
}

impl Default for ConditionConfig {
    fn default() -> Self {
        Self {
            remove_dc: true,
            band_pass: BandPass {
                low_hz: 20.0,
                high_hz: 450.0,
                order: 4,
            },
            notch: Some(Notch {
                quality: 30.0,
                harmonics: vec![1, 3],
            }),
            envelope: Envelope::LowPass {
                cutoff_hz: 6.0,
                order: 4,
            },
            envelope_padding: PadType::Even,
            clamp_envelope_at_zero: true,
            normalization: Normalization::Mvc,
            normalization_window_s: 0.5,
            max_interpolated_gap_s: 0.05,
            kinematics_cutoff_hz: 10.0,
            kinematics_derivative: Differentiation::LowPassCentral,
            inertia_kg_m2: None,
            damping_nm_s_per_rad: None,
        }
    }
}

/// A cutoff strictly below the Nyquist frequency of its signal's rate, so that a band-pass
/// cannot silently become a high-pass; the error names the field, its value and the rate.
fn below_nyquist(name: &str, hz: f64, rate: f64, signal: &str) -> Result<(), String> {
    positive(name, hz)?;
    if hz < rate / 2.0 {
        Ok(())
    } else {
        Err(format!(
            "{name} = {hz} Hz: must be below the Nyquist frequency {} Hz of the {signal} rate {rate} Hz",
            rate / 2.0
        ))
    }
}

/// The largest Butterworth order the design accepts here: zero-phase filtering doubles it, and
/// beyond about 8 the sections' poles crowd the unit circle at low cutoffs.
pub const MAX_FILTER_ORDER: usize = 8;

impl ConditionConfig {
    /// Checks every field against its allowed range and the dataset's rates, once, before any
    /// work: an error names the field, its value and the range. The EMG chain (band-pass,
    /// notch, envelope) is checked only for datasets with raw EMG (every format but `opensim`,
    /// whose envelopes pass through); every cutoff must lie strictly below the Nyquist
    /// frequency of its signal's rate, so a band-pass cannot silently become a high-pass.
    pub fn validate_for(&self, manifest: &Manifest) -> Result<(), String> {
        let sensors = &manifest.sensors;
        // OpenSim trials may declare no rate (each file has its own clock): the EMG chain does
        // not run on them, and the kinematics checks below are then made per trial against its
        // own rate ([`ConditionConfig::validate_kinematics_for_rate`]).
        let emg_rate = sensors.emg_rate_hz.unwrap_or(f64::NAN);
        let encoder_rate = sensors.declared_encoder_rate_hz();
        let order = |name: &str, n: usize| {
            if (1..=MAX_FILTER_ORDER).contains(&n) {
                Ok(())
            } else {
                Err(format!("{name} = {n}: must be in 1..={MAX_FILTER_ORDER}"))
            }
        };
        if manifest.dataset.format != "opensim" {
            let b = &self.band_pass;
            below_nyquist("band_pass.low_hz", b.low_hz, emg_rate, "EMG")?;
            below_nyquist("band_pass.high_hz", b.high_hz, emg_rate, "EMG")?;
            if b.low_hz >= b.high_hz {
                return Err(format!(
                    "band_pass: low_hz = {} must be below high_hz = {}",
                    b.low_hz, b.high_hz
                ));
            }
            order("band_pass.order", b.order)?;
            if let Some(n) = &self.notch {
                positive("notch.quality", n.quality)?;
                if let Some(mains) = sensors.mains_hz {
                    for &h in &n.harmonics {
                        if h == 0 {
                            return Err(
                                "notch.harmonics: 0 is not a harmonic (1 = the mains frequency)"
                                    .into(),
                            );
                        }
                        below_nyquist(
                            &format!("notch.harmonics ({h} × {mains} Hz mains)"),
                            f64::from(h) * mains,
                            emg_rate,
                            "EMG",
                        )?;
                    }
                }
            }
            match self.envelope {
                Envelope::LowPass {
                    cutoff_hz,
                    order: n,
                } => {
                    below_nyquist("envelope.cutoff_hz", cutoff_hz, emg_rate, "EMG")?;
                    order("envelope.order", n)?;
                }
                Envelope::MovingRms { window_samples } => {
                    if window_samples == 0 {
                        return Err("envelope.window_samples = 0: must be ≥ 1".into());
                    }
                }
            }
        }
        positive("normalization_window_s", self.normalization_window_s)?;
        non_negative("max_interpolated_gap_s", self.max_interpolated_gap_s)?;
        if let Some(rate) = encoder_rate {
            self.validate_kinematics_for_rate(rate)?;
        }
        for (name, v) in [
            ("inertia_kg_m2", self.inertia_kg_m2),
            ("damping_nm_s_per_rad", self.damping_nm_s_per_rad),
        ] {
            if let Some(v) = v {
                non_negative(name, v)?;
            }
        }
        Ok(())
    }

    /// The kinematics settings against one kinematics rate: the low-pass cutoff below its
    /// Nyquist frequency, the Savitzky–Golay window against its polynomial order, the
    /// observer's gains. `validate_for` runs it with a declared rate; conditioning runs it per
    /// trial when the files carry their own clocks.
    pub fn validate_kinematics_for_rate(&self, encoder_rate: f64) -> Result<(), String> {
        below_nyquist(
            "kinematics_cutoff_hz",
            self.kinematics_cutoff_hz,
            encoder_rate,
            "kinematics",
        )?;
        match self.kinematics_derivative {
            Differentiation::LowPassCentral => {}
            Differentiation::SavitzkyGolay {
                window_s,
                polyorder,
            } => {
                positive("kinematics_derivative.window_s", window_s)?;
                let window = ((window_s * encoder_rate / 2.0).round() as usize) * 2 + 1;
                if polyorder < 2 || polyorder >= window {
                    return Err(format!(
                        "kinematics_derivative.polyorder = {polyorder}: must be ≥ 2 (acceleration) and below the window's {window} samples ({window_s} s at {encoder_rate} Hz)"
                    ));
                }
            }
            Differentiation::HighGainObserver {
                gamma,
                epsilon,
                substeps,
            } => {
                positive("kinematics_derivative.gamma", gamma)?;
                positive("kinematics_derivative.epsilon", epsilon)?;
                if substeps == 0 {
                    return Err("kinematics_derivative.substeps = 0: must be ≥ 1".into());
                }
            }
        }
        Ok(())
    }
}
