//! Nominal parameter sets: data files with their sources, read into a [`KneeModel`].

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::geometry::{GeometryExtension, LengthPolynomial};
use crate::knee::KneeModel;
use crate::muscle::{ModelOptions, Muscle, MuscleParameters, MuscleTendonUnit};

/// The gait2392 set shipped with the crate (`data/nominal_gait2392.toml`).
pub const GAIT2392_TOML: &str = include_str!("../data/nominal_gait2392.toml");

/// Why a parameter set could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ParameterSetError {
    /// The file could not be read.
    #[error("cannot read parameter set {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What the system reported.
        source: std::io::Error,
    },
    /// The text is not a valid set; the message names the muscle and field.
    #[error("parameter set {origin}: {message}")]
    Invalid {
        /// The file (or `built-in gait2392`).
        origin: String,
        /// What is wrong, naming the muscle and field.
        message: String,
    },
}

/// One muscle's row of a parameter file, in the file's units (pennation in degrees).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleRecord {
    /// The model muscle.
    pub muscle: Muscle,
    /// The unit's name in its source (e.g. gait2392's `rect_fem_r`).
    #[serde(default)]
    pub source_name: Option<String>,
    /// Fmax [N].
    pub max_isometric_force_n: f64,
    /// ψ_o, the pennation at optimal fiber length [deg].
    pub pennation_at_optimal_deg: f64,
    /// l_o^m [m].
    pub optimal_fiber_length_m: f64,
    /// A of Eq. 1, the shape of the excitation–activation curve (−3 < A < 0).
    pub activation_shape: f64,
    /// C0 of Eq. 6 [m].
    pub length_c0_m: f64,
    /// C1 of Eq. 6 [m/rad].
    pub length_c1_m_per_rad: f64,
    /// C2 of Eq. 6 [m/rad²].
    pub length_c2_m_per_rad2: f64,
    /// l_s^t [m].
    pub tendon_slack_length_m: f64,
    /// Eq. 6's fixed multi-joint terms (see [`GeometryExtension`]); absent: the paper's
    /// quadratic in the knee angle alone.
    #[serde(default, skip_serializing_if = "GeometryExtension::is_empty")]
    pub geometry: GeometryExtension,
}

/// A named set of nominal parameters: one record per muscle–tendon unit of the model (the
/// paper's six in the shipped `gait2392` set; any of [`Muscle::KNOWN`], each once).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterSet {
    /// The set's name, recorded in the calibration's provenance.
    pub name: String,
    /// Where the values come from.
    #[serde(default)]
    pub description: String,
    /// One record per unit.
    pub muscle: Vec<MuscleRecord>,
}

/// Finite and above zero (NaN fails).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl ParameterSet {
    /// The shipped gait2392 set (paper 000's six muscles).
    pub fn gait2392() -> Self {
        Self::from_toml(GAIT2392_TOML, "built-in gait2392")
            .expect("the shipped parameter file is valid")
    }

    /// Reads and checks a parameter file.
    pub fn from_path(path: &Path) -> Result<Self, ParameterSetError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParameterSetError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and checks a set: at least one muscle, none twice, physical ranges respected.
    /// Records are kept in [`Muscle::index`] order, whatever the file's order.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ParameterSetError> {
        let mut set: ParameterSet =
            toml::from_str(text).map_err(|e| ParameterSetError::Invalid {
                origin: origin.to_string(),
                message: e.to_string(),
            })?;
        set.muscle.sort_by_key(|r| r.muscle.index());
        set.validate(origin)?;
        Ok(set)
    }

    /// The checks of [`ParameterSet::from_toml`], for a set built in code.
    pub fn validate(&self, origin: &str) -> Result<(), ParameterSetError> {
        let invalid = |message: String| ParameterSetError::Invalid {
            origin: origin.to_string(),
            message,
        };
        if self.muscle.is_empty() {
            return Err(invalid("the set has no muscle".into()));
        }
        for muscle in Muscle::KNOWN {
            let count = self.muscle.iter().filter(|r| r.muscle == muscle).count();
            if count > 1 {
                return Err(invalid(format!(
                    "muscle {} appears {count} times, expected at most once",
                    muscle.name()
                )));
            }
        }
        for r in &self.muscle {
            let name = r.muscle.name();
            r.geometry
                .validate()
                .map_err(|e| invalid(format!("{name}.geometry: {e}")))?;
            if let Some(joint) = r.geometry.joint {
                if r.muscle.second_joint() != Some(joint) {
                    return Err(invalid(format!(
                        "{name}.geometry: {name} does not cross the {} joint",
                        joint.name()
                    )));
                }
            }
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
        Ok(())
    }

    /// The record of `muscle`, if the set has it.
    pub fn record(&self, muscle: Muscle) -> Option<&MuscleRecord> {
        self.muscle.iter().find(|r| r.muscle == muscle)
    }

    /// The set's muscles, in [`Muscle::index`] order.
    pub fn muscles(&self) -> Vec<Muscle> {
        self.muscle.iter().map(|r| r.muscle).collect()
    }

    /// Whether the set has the paper's six muscles and no other (the Table 1 model).
    pub fn is_paper_six(&self) -> bool {
        self.muscles() == Muscle::PAPER
    }

    /// The seven parameters of the paper's six, in [`Muscle::PAPER`] order; an error for a set
    /// that is not exactly those six (the simulator and the paper-six tools need them).
    pub fn paper_parameters(&self) -> Result<[MuscleParameters; 6], ParameterSetError> {
        self.require_paper_six()?;
        Ok(std::array::from_fn(|i| self.muscle[i].parameters()))
    }

    /// The tendon slack lengths of the paper's six, in [`Muscle::PAPER`] order.
    pub fn paper_tendon_slack_lengths_m(&self) -> Result<[f64; 6], ParameterSetError> {
        self.require_paper_six()?;
        Ok(std::array::from_fn(|i| {
            self.muscle[i].tendon_slack_length_m
        }))
    }

    fn require_paper_six(&self) -> Result<(), ParameterSetError> {
        if self.is_paper_six() {
            return Ok(());
        }
        Err(ParameterSetError::Invalid {
            origin: self.name.clone(),
            message: format!(
                "needs exactly the six muscles of paper 000 ({}), has {}",
                Muscle::PAPER.map(|m| m.name()).join(", "),
                self.muscles()
                    .iter()
                    .map(|m| m.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
    }

    /// Every unit of the set with its nominal parameters and geometry.
    pub fn units(&self) -> Vec<MuscleTendonUnit> {
        self.muscle.iter().map(MuscleRecord::unit).collect()
    }

    /// The model with these nominal parameters.
    pub fn model(&self, options: ModelOptions) -> KneeModel {
        KneeModel {
            units: self.units(),
            options,
        }
    }
}

impl MuscleRecord {
    /// The seven calibrated parameters in SI units.
    pub fn parameters(&self) -> MuscleParameters {
        MuscleParameters {
            max_isometric_force_n: self.max_isometric_force_n,
            pennation_at_optimal_rad: self.pennation_at_optimal_deg.to_radians(),
            optimal_fiber_length_m: self.optimal_fiber_length_m,
            activation_shape: self.activation_shape,
            length: LengthPolynomial {
                c0_m: self.length_c0_m,
                c1_m_per_rad: self.length_c1_m_per_rad,
                c2_m_per_rad2: self.length_c2_m_per_rad2,
            },
        }
    }

    /// The record as a model unit (pennation in radians).
    pub fn unit(&self) -> MuscleTendonUnit {
        MuscleTendonUnit {
            muscle: self.muscle,
            parameters: self.parameters(),
            tendon_slack_length_m: self.tendon_slack_length_m,
            geometry: self.geometry.clone(),
        }
    }
}

/// A paper-six model from explicit per-muscle parameters (e.g. a subject's true or fitted
/// values), knee-only geometry.
pub fn model_with_parameters(
    parameters: &[MuscleParameters; 6],
    tendon_slack_lengths_m: &[f64; 6],
    options: ModelOptions,
) -> KneeModel {
    let units = Muscle::PAPER
        .iter()
        .map(|&m| MuscleTendonUnit {
            muscle: m,
            parameters: parameters[m.index()],
            tendon_slack_length_m: tendon_slack_lengths_m[m.index()],
            geometry: GeometryExtension::default(),
        })
        .collect();
    KneeModel { units, options }
}
