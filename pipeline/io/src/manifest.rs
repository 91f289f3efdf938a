//! Dataset manifests (`datasets/*.toml` or `<dataset>/manifest.toml`): what the files of a
//! dataset are, which subject and trial each belongs to, and the sensor constants needed to
//! read them. The format is documented in `datasets/README.md`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::msgs::MessageEncoding;
use crate::IoError;

/// Newest manifest format version this build reads.
pub const MANIFEST_VERSION: u32 = 1;

/// A dataset: its format and sensors, its channels, subjects and trials (`manifest.toml`; `datasets/README.md` documents every key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The manifest format's version (1).
    pub manifest_version: u32,
    /// Name, format and origin of the dataset.
    pub dataset: DatasetInfo,
    /// Sampling rates and sensor constants.
    pub sensors: Sensors,
    /// How MCAP trials are laid out (format `mcap`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mcap: Option<McapLayout>,
    /// How OpenSim trials are laid out (format `opensim`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub opensim: Option<OpenSimLayout>,
    /// How delimited-text trials are laid out (format `delimited`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delimited: Option<DelimitedLayout>,
    /// The EMG (or envelope) channels and the muscles they record.
    pub channels: Vec<EmgChannel>,
    /// The subjects and their anthropometrics.
    pub subjects: Vec<Subject>,
    /// Every trial, with its file, task and role.
    pub trials: Vec<Trial>,
}

/// What the dataset is and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    /// The dataset's name (the default output root is `outputs/<name>`).
    pub name: String,
    /// A sentence for people.
    #[serde(default)]
    pub description: String,
    /// `mcap`, `opensim` or `delimited`.
    pub format: String,
    /// Protocol the trials follow, e.g. `karavas2015_table1`.
    #[serde(default)]
    pub protocol: String,
    /// How the data came to be (e.g. the generator command and seed).
    #[serde(default)]
    pub provenance: String,
}

/// Sensor constants (paper 000 §4; the values of the synthetic logger are in its manifest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// EMG sampling rate [Hz]. Required for `mcap` and `delimited` (their samples are counted
    /// on it); for `opensim` optional: each storage file's rate comes from its own time column,
    /// and a declared rate is a check that the envelope files are on that clock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emg_rate_hz: Option<f64>,
    /// Encoder (kinematics) rate [Hz]; the EMG rate when absent. For `opensim`, a check of the
    /// kinematics file's own rate when given.
    #[serde(default)]
    pub encoder_rate_hz: Option<f64>,
    /// ADC resolution; rails are at ±2^(bits−1) counts.
    #[serde(default)]
    pub emg_adc_bits: Option<u32>,
    /// Volts per ADC count, for EMG logged in counts.
    #[serde(default)]
    pub emg_volts_per_count: Option<f64>,
    /// Amplifier gain (V at the ADC per V at the skin).
    #[serde(default)]
    pub emg_gain: Option<f64>,
    /// Mains frequency [Hz], for the notch filters.
    #[serde(default)]
    pub mains_hz: Option<f64>,
    /// Knee encoder resolution [counts per revolution].
    #[serde(default)]
    pub knee_encoder_counts_per_rev: Option<u64>,
    /// Motor encoder resolution [counts per revolution].
    #[serde(default)]
    pub motor_encoder_counts_per_rev: Option<u64>,
    /// Spring encoder resolution [counts per revolution].
    #[serde(default)]
    pub spring_encoder_counts_per_rev: Option<u64>,
    /// N of paper 000 §6.1 (θ_e = θ_m / N).
    #[serde(default)]
    pub gear_ratio: Option<f64>,
    /// K_s of the series elastic actuator [N·m/rad].
    #[serde(default)]
    pub series_stiffness_nm_per_rad: Option<f64>,
}

impl Sensors {
    /// The declared EMG rate, for the formats that count samples on it (the manifest check
    /// makes it present for them); the error names the field.
    pub fn required_emg_rate_hz(&self) -> Result<f64, String> {
        self.emg_rate_hz
            .ok_or_else(|| "sensors.emg_rate_hz is required for this format".to_string())
    }

    /// The declared kinematics rate: `encoder_rate_hz`, else `emg_rate_hz`.
    pub fn declared_encoder_rate_hz(&self) -> Option<f64> {
        self.encoder_rate_hz.or(self.emg_rate_hz)
    }
}

/// Time source for MCAP samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeSource {
    /// The message's `header.stamp` (the sensor's clock).
    HeaderStamp,
    /// The MCAP record's log time (the logger's receive clock).
    LogTime,
}

/// Topics and conventions of an MCAP dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct McapLayout {
    /// The topic of the EMG messages.
    pub emg_topic: String,
    /// The topic of the `sensor_msgs/JointState` messages.
    pub joint_state_topic: String,
    /// The topic of the exoskeleton's commands, when logged.
    #[serde(default)]
    pub exo_command_topic: Option<String>,
    /// Which clock the samples are timed by.
    pub time_source: TimeSource,
    /// JointState joint names of the knee, motor and spring encoders.
    pub knee_joint: String,
    /// See `knee_joint`.
    pub motor_joint: String,
    /// See `knee_joint`.
    pub spring_joint: String,
    /// The knee encoder as flexion-positive radians: `knee = sign · position + offset`
    /// (defaults 1 and 0: the project's logger already writes that; a trial's
    /// `knee_angle_sign` overrides the sign).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub knee_angle_sign: f64,
    /// See `knee_angle_sign` [deg].
    #[serde(default, skip_serializing_if = "is_zero")]
    pub knee_angle_offset_deg: f64,
    /// JointState names of the hip flexion and ankle angles [rad] (flexion and dorsiflexion
    /// positive), for the multi-joint geometry of Eq. 6 (biarticular units); absent: the trial
    /// has no second-joint angles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hip_flexion_joint: Option<String>,
    /// See `hip_flexion_joint`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ankle_angle_joint: Option<String>,
}

fn is_one(x: &f64) -> bool {
    *x == 1.0
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Unit of an angle column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AngleUnit {
    /// Degrees.
    Deg,
    /// Radians.
    Rad,
}

impl AngleUnit {
    /// `value` in this unit, in radians.
    pub fn to_radians(self, value: f64) -> f64 {
        match self {
            AngleUnit::Deg => value.to_radians(),
            AngleUnit::Rad => value,
        }
    }
}

/// Unit of a voltage column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum VoltageUnit {
    /// Volts.
    V,
    /// Millivolts.
    #[serde(rename = "mV")]
    MilliVolt,
    /// Microvolts.
    #[serde(rename = "uV")]
    MicroVolt,
}

impl VoltageUnit {
    /// Volts per unit.
    pub fn volts_per_unit(self) -> f64 {
        match self {
            VoltageUnit::V => 1.0,
            VoltageUnit::MilliVolt => 1e-3,
            VoltageUnit::MicroVolt => 1e-6,
        }
    }

    /// The unit's symbol (`V`, `mV`, `uV`).
    pub fn symbol(self) -> &'static str {
        match self {
            VoltageUnit::V => "V",
            VoltageUnit::MilliVolt => "mV",
            VoltageUnit::MicroVolt => "uV",
        }
    }
}

fn one() -> f64 {
    1.0
}

fn default_rate_tolerance() -> f64 {
    0.01
}

/// A knee angle column and how to read it as flexion-positive radians:
/// `knee_angle_rad = sign · to_radians(value) + offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KneeAngleColumn {
    /// The column's label.
    pub column: String,
    /// The column's unit.
    pub unit: AngleUnit,
    /// +1 when the column grows with flexion, −1 when flexion is negative (OpenSim's `knee_angle_r`).
    /// A trial's `knee_angle_sign` overrides it.
    #[serde(default = "one")]
    pub sign: f64,
    /// Added after the sign [deg].
    #[serde(default)]
    pub offset_deg: f64,
}

/// OpenSim storage trials: each trial's `path` is a directory holding these files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenSimLayout {
    /// Processed EMG envelopes, one column per channel of `[[channels]]`.
    pub envelope_file: String,
    /// What the envelopes were normalized to, as the dataset declares it. Conditioning passes them
    /// through and records this as the normalization method.
    pub envelope_normalization: String,
    /// Inverse-kinematics file holding the knee angle.
    pub kinematics_file: String,
    /// The knee angle column of the kinematics file.
    pub knee_angle: KneeAngleColumn,
    /// The hip flexion angle (flexion positive) in the kinematics file, for the multi-joint
    /// geometry of rectus femoris and the long hamstrings; `sign` makes the column flexion
    /// positive (OpenSim's `hip_flexion_r` already is).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hip_flexion: Option<KneeAngleColumn>,
    /// The ankle angle (dorsiflexion positive, OpenSim's `ankle_angle_r`), for the gastrocnemii.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ankle_angle: Option<KneeAngleColumn>,
    /// Per-trial musculotendon geometry from OpenSim's MuscleAnalysis (the files CEINMS users
    /// hand their trials over with), an alternative to the polynomial of Eq. 6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub muscle_analysis: Option<MuscleAnalysisFiles>,
    /// Inverse-dynamics file holding the knee moment, if any.
    #[serde(default)]
    pub dynamics_file: Option<String>,
    /// The knee moment's column in the dynamics file.
    #[serde(default)]
    pub knee_moment_column: Option<String>,
    /// +1 when the moment column is flexion positive (the model's convention), −1 when it is
    /// extension positive (OpenSim's `knee_angle_r_moment`, since flexion is negative there).
    #[serde(default = "one")]
    pub knee_moment_sign: f64,
    /// Largest relative difference between a file's own rate (from its time column) and a
    /// declared one (`sensors.emg_rate_hz`, `sensors.encoder_rate_hz`), and between the
    /// dynamics and MuscleAnalysis files' rates and the kinematics file's: "the same clock".
    /// It never lets samples in between be invented.
    #[serde(default = "default_rate_tolerance")]
    pub rate_tolerance: f64,
}

/// The storage files OpenSim's MuscleAnalysis writes for a trial, on the kinematics file's
/// clock: `<name>_MuscleAnalysis_Length.sto` (musculotendon length l_mt [m] per unit) and
/// `<name>_MuscleAnalysis_MomentArm_<knee coordinate>.sto` (moment arm about the knee [m]).
/// With them a unit's l_mt(t) and r(t) are OpenSim's own values frame by frame; Eq. 6's
/// calibrated C0–C2 then act as shifts from the nominal polynomial (see the calibrate crate).
/// `{trial}` in a file name stands for the trial's id (`"{trial}_MuscleAnalysis_Length.sto"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleAnalysisFiles {
    /// The lengths file name.
    pub length_file: String,
    /// The moment arms file name.
    pub knee_moment_arm_file: String,
    /// Turns the file's moment arm into this project's r = ∂l_mt/∂θ (θ knee flexion). +1 for
    /// OpenSim's `knee_angle_r`: OpenSim's moment arm is −∂l_mt/∂q and q = −θ there.
    #[serde(default = "one")]
    pub moment_arm_sign: f64,
    /// Unit column of both files → model muscle, e.g. `rect_fem_r = "rectus_femoris"`.
    pub units: std::collections::BTreeMap<String, String>,
}

/// What to do with a field that is not a number (e.g. `7.5V` in one UCI file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BadFieldPolicy {
    /// The file is rejected with the field's line and column.
    #[default]
    Reject,
    /// The field becomes an absent sample and a warning names it.
    Missing,
}

/// How a delimited file's header declares channel units, when it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeaderStyle {
    /// Nothing to check.
    None,
    /// Biometrics DataLOG export: `Channel 1: 'RF', 5681 values, engineering units: mV, …`.
    Datalog,
}

/// Delimited-text trials: one file per trial, EMG channels named by `[[channels]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelimitedLayout {
    /// `","`, `";"`, `"\t"` or `"whitespace"`.
    pub delimiter: String,
    /// Lines before the label row (or the data, when `columns` is given).
    #[serde(default)]
    pub header_lines: usize,
    /// Column names in file order when the file has no label row.
    #[serde(default)]
    pub columns: Option<Vec<String>>,
    /// A time column in seconds; without one, rows are at `sensors.emg_rate_hz`.
    #[serde(default)]
    pub time_column: Option<String>,
    /// The EMG columns' unit.
    pub emg_unit: VoltageUnit,
    /// The knee angle column, when the files have one.
    #[serde(default)]
    pub knee_angle: Option<KneeAngleColumn>,
    /// What the header declares about units, to check.
    #[serde(default = "default_header_style")]
    pub header_style: HeaderStyle,
    /// `reject` (default) or `missing`: what a non-numeric field does.
    #[serde(default)]
    pub bad_fields: BadFieldPolicy,
    /// Largest relative difference between the time column's rate and `sensors.emg_rate_hz`.
    #[serde(default = "default_rate_tolerance")]
    pub rate_tolerance: f64,
}

fn default_header_style() -> HeaderStyle {
    HeaderStyle::None
}

impl DelimitedLayout {
    /// The delimiter as a character; `None` for whitespace.
    pub fn delimiter_char(&self) -> Result<Option<char>, String> {
        match self.delimiter.as_str() {
            "whitespace" => Ok(None),
            "\\t" | "tab" => Ok(Some('\t')),
            d if d.chars().count() == 1 => Ok(d.chars().next()),
            d => Err(format!(
                "delimiter {d:?} is not one character, \"\\t\" or \"whitespace\""
            )),
        }
    }
}

/// An EMG channel and the model muscle it records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmgChannel {
    /// The channel's name in the files or messages.
    pub name: String,
    /// The model muscle it records (`None`: read but not used).
    #[serde(default)]
    pub muscle: Option<String>,
    /// Further model muscles this channel's envelope stands in for, when they have no electrode of
    /// their own (e.g. semitendinosus driven by the semimembranosus channel, as CEINMS does).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub also_drives: Vec<String>,
}

/// A subject and the anthropometrics of Eq. 13.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    /// The subject's id, unique in the manifest.
    pub id: String,
    /// Body mass [kg].
    #[serde(default)]
    pub body_mass_kg: Option<f64>,
    /// m_sh + m_lseg of Eq. 13 are given separately when known.
    #[serde(default)]
    pub shank_mass_kg: Option<f64>,
    /// See `shank_mass_kg`.
    #[serde(default)]
    pub exo_lower_segment_mass_kg: Option<f64>,
    /// l_COM of Eq. 13 [m].
    #[serde(default)]
    pub com_distance_m: Option<f64>,
}

/// A trial: one file (or OpenSim folder) of one subject doing one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trial {
    /// The subject's id.
    pub subject: String,
    /// The trial's id, unique per subject.
    pub id: String,
    /// The trial's number in its protocol (Table 1 numbers them), when it has one.
    #[serde(default)]
    pub number: Option<i32>,
    /// `flexion`, `extension`, `mvc_extension`, `mvc_flexion`, `gait`, `other`.
    pub task: String,
    /// `calibration`, `validation`, `normalization` or `unassigned`.
    pub role: String,
    /// `seated`, `standing` or `other` (the default), as the protocol describes the trial.
    #[serde(default = "default_posture")]
    pub posture: String,
    /// The knee angle at which the shank is vertical [deg] (the zero of Eq. 13's sine).
    #[serde(default)]
    pub shank_vertical_knee_angle_deg: Option<f64>,
    /// The exoskeleton's equilibrium angle during the trial [deg], when it holds one.
    #[serde(default)]
    pub exo_equilibrium_deg: Option<f64>,
    /// The exoskeleton's stiffness during the trial [N·m/rad], when it holds one.
    #[serde(default)]
    pub exo_stiffness_nm_per_rad: Option<f64>,
    /// Source file, relative to the data root.
    pub path: String,
    /// The message encoding, when a trial's file differs from the rest.
    #[serde(default)]
    pub encoding: Option<MessageEncoding>,
    /// Overrides the layout's knee-angle sign for this trial (the UCI goniometer was mounted
    /// either way round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub knee_angle_sign: Option<f64>,
    /// The analysis window `[t0, t1]` [s, the source files' own time]: the rows that are fitted
    /// and scored (OpenSim trials). Without it, the window is where the kinematics, the
    /// dynamics and the MuscleAnalysis files all have samples. Envelopes before it are kept as
    /// history for the delay and the activation dynamics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_s: Option<[f64; 2]>,
}

fn default_posture() -> String {
    "other".to_string()
}

impl Manifest {
    /// Reads and checks a manifest file.
    pub fn from_path(path: &Path) -> Result<Self, IoError> {
        let text = std::fs::read_to_string(path).map_err(|e| IoError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Parses and checks a manifest; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, IoError> {
        let invalid = |message: String| IoError::Invalid {
            path: origin.display().to_string(),
            message,
        };
        let manifest: Manifest = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        if manifest.manifest_version > MANIFEST_VERSION {
            return Err(invalid(format!(
                "manifest_version {} is newer than this build reads ({MANIFEST_VERSION})",
                manifest.manifest_version
            )));
        }
        if manifest.dataset.format != "opensim" && manifest.sensors.emg_rate_hz.is_none() {
            return Err(invalid(format!(
                "sensors.emg_rate_hz is required for format = {:?} (only opensim files carry their own clock)",
                manifest.dataset.format
            )));
        }
        for trial in &manifest.trials {
            if let Some([t0, t1]) = trial.window_s {
                if !(t0.is_finite() && t1.is_finite() && t0 < t1) {
                    return Err(invalid(format!(
                        "trial {} of subject {}: window_s = [{t0}, {t1}] must be two finite times, the first before the second",
                        trial.id, trial.subject
                    )));
                }
            }
            if !manifest.subjects.iter().any(|s| s.id == trial.subject) {
                return Err(invalid(format!(
                    "trial {} names unknown subject {}",
                    trial.id, trial.subject
                )));
            }
            if manifest
                .trials
                .iter()
                .filter(|t| t.subject == trial.subject && t.id == trial.id)
                .count()
                > 1
            {
                return Err(invalid(format!(
                    "trial {} of subject {} is listed twice",
                    trial.id, trial.subject
                )));
            }
        }
        Ok(manifest)
    }

    /// The manifest as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("manifests serialize")
    }

    /// Overrides the trials' roles from the command line: `calibrate_on` and `validate_on` each
    /// name trial ids or tasks (a name may be either). When `calibrate_on` is given the
    /// calibration trials are exactly those it names, the manifest's others becoming
    /// `unassigned`; likewise `validate_on` for validation. A name that matches no trial, or a
    /// trial named by both, is an error naming it (and the ids and tasks there are).
    pub fn override_split(
        &mut self,
        calibrate_on: &[String],
        validate_on: &[String],
    ) -> Result<(), String> {
        let matches =
            |t: &Trial, names: &[String]| names.iter().any(|n| *n == t.id || *n == t.task);
        for (flag, names) in [
            ("--calibrate-on", calibrate_on),
            ("--validate-on", validate_on),
        ] {
            for name in names {
                if !self.trials.iter().any(|t| t.id == *name || t.task == *name) {
                    let ids: std::collections::BTreeSet<&str> =
                        self.trials.iter().map(|t| t.id.as_str()).collect();
                    let tasks: std::collections::BTreeSet<&str> =
                        self.trials.iter().map(|t| t.task.as_str()).collect();
                    return Err(format!(
                        "{flag} {name}: no trial has that id or task (ids: {}; tasks: {})",
                        ids.into_iter().collect::<Vec<_>>().join(", "),
                        tasks.into_iter().collect::<Vec<_>>().join(", ")
                    ));
                }
            }
        }
        if let Some(t) = self
            .trials
            .iter()
            .find(|t| matches(t, calibrate_on) && matches(t, validate_on))
        {
            return Err(format!(
                "trial {} of subject {} is named by both --calibrate-on and --validate-on",
                t.id, t.subject
            ));
        }
        for trial in &mut self.trials {
            let (calibrate, validate) = (matches(trial, calibrate_on), matches(trial, validate_on));
            if calibrate {
                trial.role = "calibration".into();
            } else if validate {
                trial.role = "validation".into();
            } else if (!calibrate_on.is_empty() && trial.role == "calibration")
                || (!validate_on.is_empty() && trial.role == "validation")
            {
                trial.role = "unassigned".into();
            }
        }
        Ok(())
    }

    /// The subject with id `id`.
    pub fn subject(&self, id: &str) -> Option<&Subject> {
        self.subjects.iter().find(|s| s.id == id)
    }

    /// Resolves a trial's path against a data root.
    pub fn trial_path(&self, data_root: &Path, trial: &Trial) -> PathBuf {
        data_root.join(&trial.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> Manifest {
        let text = r#"
manifest_version = 1
[dataset]
name = "lab"
format = "opensim"
[sensors]
[[channels]]
name = "RF"
[[subjects]]
id = "A"
[[trials]]
subject = "A"
id = "normal2"
task = "normal"
role = "calibration"
path = "n"
[[trials]]
subject = "A"
id = "crouch3"
task = "crouch"
role = "validation"
path = "c"
[[trials]]
subject = "A"
id = "normal4"
task = "normal"
role = "unassigned"
path = "n4"
"#;
        Manifest::from_toml(text, Path::new("lab.toml")).unwrap()
    }

    fn roles(m: &Manifest) -> Vec<&str> {
        m.trials.iter().map(|t| t.role.as_str()).collect()
    }

    #[test]
    fn the_command_line_split_overrides_the_manifest_roles() {
        // The reverse split, by task.
        let mut m = lab();
        m.override_split(&["crouch".into()], &["normal".into()])
            .unwrap();
        assert_eq!(roles(&m), ["validation", "calibration", "validation"]);
        // By trial id, one side only: the other side's manifest roles stay.
        let mut m = lab();
        m.override_split(&["normal4".into()], &[]).unwrap();
        assert_eq!(roles(&m), ["unassigned", "validation", "calibration"]);
        // Nothing given: the manifest as it is.
        let mut m = lab();
        m.override_split(&[], &[]).unwrap();
        assert_eq!(roles(&m), ["calibration", "validation", "unassigned"]);
    }

    #[test]
    fn a_split_that_names_nothing_or_a_trial_twice_is_an_error() {
        let e = lab().override_split(&["stairs".into()], &[]).unwrap_err();
        assert!(
            e.contains("--calibrate-on stairs")
                && e.contains("ids: crouch3, normal2, normal4")
                && e.contains("tasks: crouch, normal"),
            "{e}"
        );
        let e = lab()
            .override_split(&["normal".into()], &["normal2".into()])
            .unwrap_err();
        assert!(
            e.contains("trial normal2 of subject A is named by both"),
            "{e}"
        );
    }

    #[test]
    fn sensors_rates_are_optional_only_where_files_carry_their_own_clocks() {
        assert_eq!(lab().sensors.emg_rate_hz, None);
        let text = "manifest_version = 1\nchannels = []\nsubjects = []\ntrials = []\n[dataset]\nname = \"x\"\nformat = \"mcap\"\n[sensors]\n";
        let e = Manifest::from_toml(text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sensors.emg_rate_hz is required for format = \"mcap\""),
            "{e}"
        );
    }
}
