//! Nominal parameter sets: data files with their sources, read into a [`KneeModel`].

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::geometry::LengthPolynomial;
use crate::knee::KneeModel;
use crate::muscle::{ModelOptions, Muscle, MuscleParameters, MuscleTendonUnit};

/// The gait2392 set shipped with the crate (`data/nominal_gait2392.toml`).
pub const GAIT2392_TOML: &str = include_str!("../data/nominal_gait2392.toml");

#[derive(Debug, thiserror::Error)]
pub enum ParameterSetError {
    #[error("cannot read parameter set {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("parameter set {origin}: {message}")]
    Invalid { origin: String, message: String },
}

/// One muscle's row of a parameter file, in the file's units (pennation in degrees).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleRecord {
    pub muscle: Muscle,
    #[serde(default)]
    pub source_name: Option<String>,
    pub max_isometric_force_n: f64,
    pub pennation_at_optimal_deg: f64,
    pub optimal_fiber_length_m: f64,
    pub activation_shape: f64,
    pub length_c0_m: f64,
    pub length_c1_m_per_rad: f64,
    pub length_c2_m_per_rad2: f64,
    pub tendon_slack_length_m: f64,
}

/// A named set of nominal parameters for the six muscles.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterSet {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub muscle: Vec<MuscleRecord>,
}

/// Finite and above zero (NaN fails).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl ParameterSet {
    pub fn gait2392() -> Self {
        Self::from_toml(GAIT2392_TOML, "built-in gait2392")
            .expect("the shipped parameter file is valid")
    }

    pub fn from_path(path: &Path) -> Result<Self, ParameterSetError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParameterSetError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and checks a set: every muscle exactly once, physical ranges respected.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ParameterSetError> {
        let invalid = |message: String| ParameterSetError::Invalid {
            origin: origin.to_string(),
            message,
        };
        let set: ParameterSet = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        for muscle in Muscle::ALL {
            let count = set.muscle.iter().filter(|r| r.muscle == muscle).count();
            if count != 1 {
                return Err(invalid(format!(
                    "muscle {} appears {count} times, expected once",
                    muscle.name()
                )));
            }
        }
        for r in &set.muscle {
            let name = r.muscle.name();
            if !positive(r.max_isometric_force_n) {
                return Err(invalid(format!(
                    "{name}: max_isometric_force_n must be > 0"
                )));
            }
            if !positive(r.optimal_fiber_length_m) || !positive(r.tendon_slack_length_m) {
                return Err(invalid(format!(
                    "{name}: fiber and tendon slack lengths must be > 0"
                )));
            }
            if !(0.0..90.0).contains(&r.pennation_at_optimal_deg) {
                return Err(invalid(format!(
                    "{name}: pennation_at_optimal_deg must be in [0, 90)"
                )));
            }
            if !(r.activation_shape > -3.0 && r.activation_shape < 0.0) {
                return Err(invalid(format!(
                    "{name}: activation_shape must be in (-3, 0) (paper 000 Eq. 1)"
                )));
            }
        }
        Ok(set)
    }

    pub fn record(&self, muscle: Muscle) -> &MuscleRecord {
        self.muscle
            .iter()
            .find(|r| r.muscle == muscle)
            .expect("validated on load")
    }

    /// The seven calibrated parameters of each muscle, in [`Muscle::ALL`] order.
    pub fn parameters(&self) -> [MuscleParameters; 6] {
        Muscle::ALL.map(|m| {
            let r = self.record(m);
            MuscleParameters {
                max_isometric_force_n: r.max_isometric_force_n,
                pennation_at_optimal_rad: r.pennation_at_optimal_deg.to_radians(),
                optimal_fiber_length_m: r.optimal_fiber_length_m,
                activation_shape: r.activation_shape,
                length: LengthPolynomial {
                    c0_m: r.length_c0_m,
                    c1_m_per_rad: r.length_c1_m_per_rad,
                    c2_m_per_rad2: r.length_c2_m_per_rad2,
                },
            }
        })
    }

    pub fn tendon_slack_lengths_m(&self) -> [f64; 6] {
        Muscle::ALL.map(|m| self.record(m).tendon_slack_length_m)
    }

    /// The model with these nominal parameters.
    pub fn model(&self, options: ModelOptions) -> KneeModel {
        model_with_parameters(&self.parameters(), &self.tendon_slack_lengths_m(), options)
    }
}

/// A model from explicit per-muscle parameters (e.g. a subject's true or fitted values).
pub fn model_with_parameters(
    parameters: &[MuscleParameters; 6],
    tendon_slack_lengths_m: &[f64; 6],
    options: ModelOptions,
) -> KneeModel {
    let units = Muscle::ALL.map(|m| MuscleTendonUnit {
        muscle: m,
        parameters: parameters[m.index()],
        tendon_slack_length_m: tendon_slack_lengths_m[m.index()],
    });
    KneeModel { units, options }
}
