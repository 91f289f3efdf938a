//! Synthetic cohorts in the exoskeleton calibration protocol of paper 000 Table 1, with the
//! ground truth no public dataset has.
//!
//! Per subject: true parameters of the knee model drawn near nominal, anthropometrics, the 40
//! quasi-static trials of Table 1 plus one MVC trial per muscle group. For each trial the knee
//! follows a smooth excursion against the exoskeleton's active stiffness and gravity; the
//! required human torque (Eq. 12) is produced by the true model through static optimization
//! with co-contraction ([`excitation`]); raw EMG is synthesized from the excitations ([`emg`]);
//! a simulated logger writes everything to one MCAP file per trial ([`logger`]). The cohort is
//! a dataset folder: `manifest.toml`, `<subject>/<trial>.mcap` and `ground_truth/*.parquet`.
//!
//! Everything is a pure function of the configuration and the seed: the same call writes the
//! same bytes.
//! ```no_run
//! use emgpipe_simulate::{generate, SimulateConfig};
//! let summary = generate(&SimulateConfig { subjects: 2, ..SimulateConfig::default() },
//!                        "out/sample".as_ref(), &|_| {})?;
//! println!("{} trials", summary.trials);
//! # Ok::<(), emgpipe_simulate::SimulationError>(())
//! ```

pub mod emg;
pub mod excitation;
pub mod logger;
pub mod protocol;
pub mod subject;
pub mod trial;
pub mod truth;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use emgpipe_io::manifest::{
    DatasetInfo, EmgChannel, Manifest, McapLayout, Sensors, Subject, TimeSource, Trial,
};
use emgpipe_io::msgs::MessageEncoding;
use emgpipe_io::{sha256_hex, write_bytes_atomic, write_parquet, Provenance};
use emgpipe_model::{model_with_parameters, ModelOptions, Muscle, ParameterSet};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::emg::EmgChannels;
use crate::logger::LoggerSpec;
use crate::protocol::{table1_trials, TrialSpec};
use crate::subject::SyntheticSubject;

/// Why a cohort could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error(
        "subject {subject}, trial {trial}: the required torque is beyond the true model's muscles"
    )]
    /// A trial asks for a torque the subject's true muscles cannot give.
    Infeasible {
        /// The subject.
        subject: String,
        /// The trial.
        trial: String,
    },
    /// Writing an MCAP file or the manifest failed.
    #[error("{0}")]
    Output(String),
    /// Writing a ground-truth table failed.
    #[error(transparent)]
    Io(#[from] emgpipe_io::IoError),
    /// The configuration is invalid; the message names the field.
    #[error("invalid configuration: {0}")]
    Config(String),
}

/// Which MCAP message encoding the trials use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncodingChoice {
    /// ROS 2 CDR for every subject.
    Cdr,
    /// JSON for every subject.
    Json,
    /// CDR for odd-numbered subjects, JSON for even: one cohort exercises both readers.
    Alternate,
}

impl EncodingChoice {
    fn for_subject(self, index: usize) -> MessageEncoding {
        match self {
            EncodingChoice::Cdr => MessageEncoding::Cdr,
            EncodingChoice::Json => MessageEncoding::Json,
            EncodingChoice::Alternate if index.is_multiple_of(2) => MessageEncoding::Cdr,
            EncodingChoice::Alternate => MessageEncoding::Json,
        }
    }
}

/// What [`generate`] makes: how many subjects, how they are drawn and how they are logged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulateConfig {
    /// Seed of every random draw: the same seed gives the same bytes.
    pub seed: u64,
    /// Subjects in the cohort.
    pub subjects: usize,
    /// MCAP message encoding.
    pub encoding: EncodingChoice,
    /// Half-width of the uniform draw of each true parameter around nominal (0.08 = ±8 %).
    pub parameter_spread: f64,
    /// Amplifier gain (V at the ADC per V at the skin).
    pub emg_gain: f64,
    /// Mains frequency of the hum [Hz].
    pub mains_hz: f64,
    /// The manifest's dataset name.
    pub dataset_name: String,
    /// Write `ground_truth/signals/` (the noise-free signals of every trial, about 30 MB per
    /// subject). The parameter and subject tables are always written.
    pub truth_signals: bool,
}

impl Default for SimulateConfig {
    fn default() -> Self {
        Self {
            seed: 2015,
            subjects: 2,
            encoding: EncodingChoice::Alternate,
            parameter_spread: 0.08,
            emg_gain: 1000.0,
            mains_hz: 50.0,
            dataset_name: "synthetic".to_string(),
            truth_signals: true,
        }
    }
}

/// What a generation wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct CohortSummary {
    /// Subjects generated.
    pub subjects: usize,
    /// Trials written.
    pub trials: usize,
    /// Bytes of MCAP written.
    pub bytes_written: u64,
    /// The `manifest.toml` written.
    pub manifest_path: PathBuf,
}

/// Progress events for a caller's progress bar.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// The number of trials it will write.
    Planned {
        /// Trials in the cohort.
        trials: usize,
    },
    /// One trial written.
    TrialDone {
        /// The subject.
        subject: String,
        /// The trial.
        trial: String,
    },
}

/// SplitMix64 finalizer: independent, reproducible streams for each subject and trial.
fn stream_seed(seed: u64, subject: usize, stream: usize) -> u64 {
    let mut z = seed
        ^ (subject as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (stream as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Draws subject `i`, redrawing (from further deterministic streams) while its true model cannot
/// hold the protocol's postures: the knee model has no hip angle (paper 000 Eq. 6), so some
/// ±8 % draws leave the seated knee at 90° with more passive extensor torque than the flexors
/// can balance, which no real subject has. Every accepted draw is still within the spread.
fn draw_feasible_subject(
    config: &SimulateConfig,
    nominal: &ParameterSet,
    i: usize,
) -> Result<(SyntheticSubject, EmgChannels), SimulationError> {
    const MAX_DRAWS: usize = 50;
    for draw in 0..MAX_DRAWS {
        // Draw 0 uses the subject's first stream, so cohorts that never redraw are unchanged.
        let stream = if draw == 0 { 0 } else { 1000 + draw };
        let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(config.seed, i, stream));
        let subject = SyntheticSubject::draw(
            format!("S{:02}", i + 1),
            nominal,
            config.parameter_spread,
            &mut rng,
        );
        if holds_protocol_postures(&subject) {
            let channels = EmgChannels::draw(config.emg_gain, config.mains_hz, &mut rng);
            return Ok((subject, channels));
        }
    }
    Err(SimulationError::Config(format!(
        "no feasible subject S{:02} in {MAX_DRAWS} draws at spread {}",
        i + 1,
        config.parameter_spread
    )))
}

/// Whether static optimization can hold every posture of both tasks against gravity alone
/// and at zero torque (the exoskeleton-stiffness load is reduced by the trial's own retries).
fn holds_protocol_postures(subject: &SyntheticSubject) -> bool {
    let model = model_with_parameters(
        &subject.true_parameters,
        &subject.tendon_slack_lengths_m,
        ModelOptions::default(),
    );
    let floors = [0.03; 6];
    let gravity = subject.gravity_moment_nm();
    (0..=16).all(|k| {
        let flexion = (2.0 + 5.0 * k as f64).to_radians();
        let seated = (90.0 - 5.0 * k as f64).to_radians();
        [
            (flexion, gravity * flexion.sin()),
            (flexion, 0.0),
            (
                seated,
                gravity * (seated - std::f64::consts::FRAC_PI_2).sin(),
            ),
            (seated, 0.0),
        ]
        .iter()
        .all(|&(q, torque)| excitation::solve_excitations(&model, torque, q, 0.0, &floors).is_ok())
    })
}

/// The EMG channel names of the synthetic logger, in [`Muscle::PAPER`] order.
pub fn channel_names() -> [String; 6] {
    Muscle::PAPER.map(|m| format!("emg_{}", m.abbreviation().to_lowercase()))
}

const BASE_START_NS: u64 = 1_765_000_000_000_000_000;

struct TrialOutput {
    trial: Trial,
    bytes: u64,
}

/// Generates a cohort into `out_dir` (created if needed; existing files are replaced).
impl SimulateConfig {
    /// Checks the fields once, before any work, naming the field and its range.
    pub fn validate(&self) -> Result<(), String> {
        if self.subjects == 0 {
            return Err("subjects = 0: at least one subject".into());
        }
        if !(0.0..=0.1).contains(&self.parameter_spread) {
            return Err(format!(
                "parameter_spread = {}: must be within [0, 0.1] (the calibration bounds are ±10 %)",
                self.parameter_spread
            ));
        }
        for (name, v) in [("emg_gain", self.emg_gain), ("mains_hz", self.mains_hz)] {
            emgpipe_io::check::positive(name, v)?;
        }
        Ok(())
    }
}

/// Generates the synthetic cohort of `config` into `out_dir`: one MCAP file per trial, `manifest.toml` and the ground truth.
pub fn generate(
    config: &SimulateConfig,
    out_dir: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CohortSummary, SimulationError> {
    config.validate().map_err(SimulationError::Config)?;
    let nominal = ParameterSet::gait2392();
    let logger = LoggerSpec::default();
    let subjects: Vec<(SyntheticSubject, EmgChannels)> = (0..config.subjects)
        .map(|i| draw_feasible_subject(config, &nominal, i))
        .collect::<Result<_, _>>()?;
    let specs = table1_trials();
    let jobs: Vec<(usize, usize)> = (0..subjects.len())
        .flat_map(|i| (0..specs.len()).map(move |j| (i, j)))
        .collect();
    progress(Progress::Planned { trials: jobs.len() });
    let config_json = serde_json::to_value(config).expect("config serializes");
    let outputs: Vec<Result<TrialOutput, SimulationError>> = jobs
        .par_iter()
        .map(|&(i, j)| {
            let (subject, channels) = &subjects[i];
            let spec = &specs[j];
            let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(config.seed, i, j + 1));
            let output = simulate_and_write(
                config,
                &config_json,
                &logger,
                subject,
                channels,
                i,
                j,
                spec,
                out_dir,
                &mut rng,
            )?;
            progress(Progress::TrialDone {
                subject: subject.id.clone(),
                trial: spec.id.clone(),
            });
            Ok(output)
        })
        .collect();
    let mut trials = Vec::with_capacity(outputs.len());
    let mut bytes_written = 0;
    for output in outputs {
        let output = output?;
        bytes_written += output.bytes;
        trials.push(output.trial);
    }

    let synthetic: Vec<SyntheticSubject> = subjects.iter().map(|(s, _)| s.clone()).collect();
    let provenance = Provenance::new("simulate", config_json.clone());
    let truth = out_dir.join("ground_truth");
    write_parquet(
        &truth.join("parameters.parquet"),
        &[truth::parameters_table(&synthetic, &nominal)?],
        &provenance,
    )?;
    write_parquet(
        &truth.join("subjects.parquet"),
        &[truth::subjects_table(
            &synthetic,
            logger.series_stiffness_nm_per_rad,
        )?],
        &provenance,
    )?;

    let manifest = cohort_manifest(config, &logger, &synthetic, trials);
    let manifest_path = out_dir.join("manifest.toml");
    write_bytes_atomic(&manifest_path, manifest.to_toml().as_bytes())?;
    Ok(CohortSummary {
        subjects: synthetic.len(),
        trials: jobs.len(),
        bytes_written,
        manifest_path,
    })
}

#[allow(clippy::too_many_arguments)]
fn simulate_and_write(
    config: &SimulateConfig,
    config_json: &serde_json::Value,
    logger: &LoggerSpec,
    subject: &SyntheticSubject,
    channels: &EmgChannels,
    subject_index: usize,
    trial_index: usize,
    spec: &TrialSpec,
    out_dir: &Path,
    rng: &mut ChaCha8Rng,
) -> Result<TrialOutput, SimulationError> {
    let model = model_with_parameters(
        &subject.true_parameters,
        &subject.tendon_slack_lengths_m,
        ModelOptions::default(),
    );
    let signals = trial::simulate_trial(subject, &model, spec, logger.encoder_rate_hz, rng)?;
    let emg_excitations = resample_linear(
        &signals.excitation,
        logger.encoder_rate_hz,
        logger.emg_rate_hz,
    );
    let volts = emg::synthesize(
        channels,
        &emg_excitations,
        logger.emg_rate_hz,
        &signals.movement_events_s,
        rng,
    );
    let encoding = config.encoding.for_subject(subject_index);
    let metadata = BTreeMap::from([
        ("subject".to_string(), subject.id.clone()),
        ("trial".to_string(), spec.id.clone()),
        ("task".to_string(), spec.task.name().to_string()),
        (
            "exo_stiffness_nm_per_rad".to_string(),
            spec.exo_stiffness_nm_per_rad.to_string(),
        ),
        (
            "exo_equilibrium_rad".to_string(),
            spec.exo_equilibrium_rad.to_string(),
        ),
        ("generator_seed".to_string(), config.seed.to_string()),
    ]);
    let start_ns = BASE_START_NS
        + subject_index as u64 * 86_400_000_000_000
        + trial_index as u64 * 60_000_000_000;
    let mut buffer = std::io::Cursor::new(Vec::new());
    logger::write_trial_mcap(
        &mut buffer,
        logger,
        encoding,
        &signals,
        &volts,
        &channel_names(),
        start_ns,
        metadata,
        rng,
    )?;
    let bytes = buffer.into_inner();
    let relative = format!("{}/{}.mcap", subject.id, spec.id);
    write_bytes_atomic(&out_dir.join(&relative), &bytes)?;
    let truth_path = out_dir
        .join("ground_truth/signals")
        .join(format!("subject={}", subject.id))
        .join(format!("trial={}.parquet", spec.id));
    if config.truth_signals {
        let provenance = Provenance::new("simulate", config_json.clone())
            .with_input(relative.clone(), sha256_hex(&bytes));
        write_parquet(
            &truth_path,
            &[truth::signals_table(&subject.id, &spec.id, &signals)?],
            &provenance,
        )?;
    }
    let trial = Trial {
        subject: subject.id.clone(),
        id: spec.id.clone(),
        number: spec.number,
        task: spec.task.name().to_string(),
        role: spec.role().to_string(),
        posture: spec.task.posture().to_string(),
        shank_vertical_knee_angle_deg: Some(spec.task.shank_vertical_knee_angle_rad().to_degrees()),
        exo_equilibrium_deg: Some(spec.exo_equilibrium_rad.to_degrees()),
        exo_stiffness_nm_per_rad: Some(spec.exo_stiffness_nm_per_rad),
        path: relative,
        encoding: Some(encoding),
        knee_angle_sign: None,
        window_s: None,
    };
    let truth_bytes = std::fs::metadata(&truth_path).map(|m| m.len()).unwrap_or(0);
    Ok(TrialOutput {
        trial,
        bytes: bytes.len() as u64 + truth_bytes,
    })
}

/// Linear interpolation of a slowly varying signal onto a faster clock.
fn resample_linear(samples: &[[f64; 6]], from_hz: f64, to_hz: f64) -> Vec<[f64; 6]> {
    if samples.is_empty() {
        return Vec::new();
    }
    let n = ((samples.len() as f64) * to_hz / from_hz).round() as usize;
    (0..n)
        .map(|k| {
            let x = k as f64 * from_hz / to_hz;
            let i = (x.floor() as usize).min(samples.len() - 1);
            let j = (i + 1).min(samples.len() - 1);
            let w = x - i as f64;
            std::array::from_fn(|c| samples[i][c] * (1.0 - w) + samples[j][c] * w)
        })
        .collect()
}

fn cohort_manifest(
    config: &SimulateConfig,
    logger: &LoggerSpec,
    subjects: &[SyntheticSubject],
    trials: Vec<Trial>,
) -> Manifest {
    Manifest {
        manifest_version: emgpipe_io::manifest::MANIFEST_VERSION,
        dataset: DatasetInfo {
            name: config.dataset_name.clone(),
            description: "Synthetic cohort in the calibration protocol of paper 000 Table 1 (emgpipe simulate)".into(),
            format: "mcap".into(),
            protocol: "karavas2015_table1".into(),
            provenance: format!(
                "emgpipe simulate --subjects {} --seed {} --encoding {} --spread {}{}",
                config.subjects,
                config.seed,
                serde_json::to_value(config.encoding).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default(),
                config.parameter_spread,
                if config.truth_signals { "" } else { " --no-truth-signals" }
            ),
        },
        sensors: Sensors {
            emg_rate_hz: Some(logger.emg_rate_hz),
            encoder_rate_hz: Some(logger.encoder_rate_hz),
            emg_adc_bits: Some(logger.emg_adc_bits),
            emg_volts_per_count: Some(logger.emg_volts_per_count),
            emg_gain: Some(config.emg_gain),
            mains_hz: Some(config.mains_hz),
            knee_encoder_counts_per_rev: Some(logger.knee_encoder_counts_per_rev),
            motor_encoder_counts_per_rev: Some(logger.motor_encoder_counts_per_rev),
            spring_encoder_counts_per_rev: Some(logger.spring_encoder_counts_per_rev),
            gear_ratio: Some(logger.gear_ratio),
            series_stiffness_nm_per_rad: Some(logger.series_stiffness_nm_per_rad),
        },
        mcap: Some(McapLayout {
            emg_topic: logger::EMG_TOPIC.into(),
            joint_state_topic: logger::JOINT_STATE_TOPIC.into(),
            exo_command_topic: Some(logger::EXO_COMMAND_TOPIC.into()),
            time_source: TimeSource::HeaderStamp,
            knee_joint: logger::KNEE_JOINT.into(),
            motor_joint: logger::MOTOR_JOINT.into(),
            spring_joint: logger::SPRING_JOINT.into(),
            knee_angle_sign: 1.0,
            knee_angle_offset_deg: 0.0,
            hip_flexion_joint: None,
            ankle_angle_joint: None,
        }),
        opensim: None,
        delimited: None,
        channels: channel_names()
            .into_iter()
            .zip(Muscle::PAPER)
            .map(|(name, m)| EmgChannel {
                name,
                muscle: Some(m.name().to_string()),
                also_drives: Vec::new(),
            })
            .collect(),
        subjects: subjects
            .iter()
            .map(|s| Subject {
                id: s.id.clone(),
                body_mass_kg: Some(s.body_mass_kg),
                shank_mass_kg: Some(s.shank_mass_kg),
                exo_lower_segment_mass_kg: Some(s.exo_lower_segment_mass_kg),
                com_distance_m: Some(s.com_distance_m),
            })
            .collect(),
        trials,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_subject_holds_the_protocol_postures_and_a_weak_one_does_not() {
        let nominal = ParameterSet::gait2392();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut subject = SyntheticSubject::draw("S".into(), &nominal, 0.0, &mut rng);
        assert!(holds_protocol_postures(&subject));
        // Flexors a tenth as strong cannot balance the seated passive extensor torque.
        for p in subject.true_parameters.iter_mut().skip(3) {
            p.max_isometric_force_n *= 0.1;
        }
        assert!(!holds_protocol_postures(&subject));
    }

    #[test]
    fn stream_seeds_differ_per_subject_and_stream() {
        let seeds = [
            stream_seed(1, 0, 0),
            stream_seed(1, 1, 0),
            stream_seed(1, 0, 1),
            stream_seed(2, 0, 0),
        ];
        for i in 0..seeds.len() {
            for j in i + 1..seeds.len() {
                assert_ne!(seeds[i], seeds[j]);
            }
        }
    }
}
