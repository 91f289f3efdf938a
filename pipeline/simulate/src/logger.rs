//! The exoskeleton logger: turns ideal signals into what a real logger records (quantized
//! encoders, ADC counts, clock jitter and drift, transport latency, dropped messages) and
//! writes one MCAP file per trial (zstd chunks, summary section with indexes).

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};

use emgpipe_io::msgs::{
    encode, EmgBatch, Float64MultiArray, Header, JointState, MessageEncoding, MultiArrayDimension,
    MultiArrayLayout, Time, EMG_BATCH, FLOAT64_MULTI_ARRAY, JOINT_STATE,
};
use mcap::records::{MessageHeader, Metadata};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::trial::TrialSignals;
use crate::SimulationError;

/// Sensor and logger constants, recorded in the dataset manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggerSpec {
    /// EMG sampling rate [Hz].
    pub emg_rate_hz: f64,
    /// Encoder sampling rate [Hz].
    pub encoder_rate_hz: f64,
    /// EMG samples per channel in one `EmgBatch`.
    pub emg_samples_per_message: usize,
    /// ADC resolution [bits].
    pub emg_adc_bits: u32,
    /// Volts per ADC count at the ADC input.
    pub emg_volts_per_count: f64,
    /// Knee encoder resolution [counts per revolution].
    pub knee_encoder_counts_per_rev: u64,
    /// Motor encoder resolution [counts per revolution].
    pub motor_encoder_counts_per_rev: u64,
    /// Spring encoder resolution [counts per revolution].
    pub spring_encoder_counts_per_rev: u64,
    /// N of paper 000 §6.1 (θ_e = θ_m / N).
    pub gear_ratio: f64,
    /// K_s of the series elastic actuator [N·m/rad].
    pub series_stiffness_nm_per_rad: f64,
    /// Rate of the exoskeleton command messages [Hz].
    pub exo_command_rate_hz: f64,
    /// Standard deviation of the encoder timestamps around the ideal clock [s].
    pub stamp_jitter_s: f64,
    /// Probability that one message is lost.
    pub drop_probability: f64,
}

impl Default for LoggerSpec {
    fn default() -> Self {
        Self {
            emg_rate_hz: 2000.0,
            encoder_rate_hz: 1000.0,
            emg_samples_per_message: 20,
            emg_adc_bits: 16,
            // ±5 V over 16 bits.
            emg_volts_per_count: 10.0 / 65536.0,
            // 17-bit absolute joint encoder.
            knee_encoder_counts_per_rev: 1 << 17,
            // 2048-line incremental encoder, quadrature decoded, on the motor side.
            motor_encoder_counts_per_rev: 4 * 2048,
            // Avago AEDA-3300 on the spring (paper 000 §4), 20 000 lines in quadrature.
            spring_encoder_counts_per_rev: 80_000,
            gear_ratio: 100.0,
            series_stiffness_nm_per_rad: 200.0,
            exo_command_rate_hz: 100.0,
            stamp_jitter_s: 20e-6,
            drop_probability: 5e-4,
        }
    }
}

/// The topic of the EMG batches.
pub const EMG_TOPIC: &str = "/emg/raw";
/// The topic of the joint states.
pub const JOINT_STATE_TOPIC: &str = "/joint_states";
/// The topic of the exoskeleton's commands.
pub const EXO_COMMAND_TOPIC: &str = "/exo/command";
/// The knee encoder's joint name.
pub const KNEE_JOINT: &str = "knee";
/// The motor encoder's joint name.
pub const MOTOR_JOINT: &str = "exo_motor";
/// The spring encoder's joint name.
pub const SPRING_JOINT: &str = "exo_spring";

fn quantize(value: f64, counts_per_rev: u64) -> f64 {
    let step = std::f64::consts::TAU / counts_per_rev as f64;
    (value / step).round() * step
}

struct Outgoing {
    log_time: u64,
    channel: u16,
    /// Assigned by the publisher, so a dropped message leaves a gap in the sequence.
    sequence: u32,
    payload: Vec<u8>,
}

/// Writes one trial's MCAP file. `start_ns` is the trial's wall-clock start.
#[allow(clippy::too_many_arguments)]
pub fn write_trial_mcap<W: Write + Seek>(
    out: W,
    spec: &LoggerSpec,
    encoding: MessageEncoding,
    signals: &TrialSignals,
    emg_volts: &[[f64; 6]],
    channel_names: &[String; 6],
    start_ns: u64,
    metadata: BTreeMap<String, String>,
    rng: &mut ChaCha8Rng,
) -> Result<(), SimulationError> {
    let mcap_error = |e: mcap::McapError| SimulationError::Output(format!("MCAP: {e}"));
    let options = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile(if encoding == MessageEncoding::Cdr {
            "ros2"
        } else {
            ""
        })
        .library(concat!("emgpipe-simulate ", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(1 << 20))
        // The summary's chunk indexes are what indexed readers need; per-message indexes would
        // add 16 uncompressed bytes per message (about 40 % of a trial file).
        .emit_message_indexes(false)
        .compression_level(12);
    let mut writer = options.create(BufWriter::new(out)).map_err(mcap_error)?;
    let mut add = |schema: &emgpipe_io::msgs::MessageSchema, topic: &str| {
        schema
            .add_channel(&mut writer, encoding, topic)
            .map_err(mcap_error)
    };
    let emg_channel = add(&EMG_BATCH, EMG_TOPIC)?;
    let joint_channel = add(&JOINT_STATE, JOINT_STATE_TOPIC)?;
    let command_channel = add(&FLOAT64_MULTI_ARRAY, EXO_COMMAND_TOPIC)?;
    writer
        .write_metadata(&Metadata {
            name: "emgpipe.trial".to_string(),
            metadata,
        })
        .map_err(mcap_error)?;

    let codec = |e: emgpipe_io::msgs::CodecError| SimulationError::Output(e.to_string());
    let jitter = Normal::new(0.0, spec.stamp_jitter_s).expect("positive jitter");
    let mut messages = Vec::new();
    // A burst outage (a USB hiccup) in some trials, on top of isolated drops.
    let burst = if rng.random_bool(0.3) {
        let begin = rng.random_range(0.1..0.9) * signals.len() as f64;
        let length = rng.random_range(5..30) as f64;
        Some((begin, begin + length))
    } else {
        None
    };

    // Joint states at the encoder rate.
    let q_step_limit = 0.4 / spec.encoder_rate_hz; // keeps jittered stamps monotonic
    for k in 0..signals.len() {
        let in_burst = burst.is_some_and(|(a, b)| (k as f64) >= a && (k as f64) < b);
        if in_burst || rng.random_bool(spec.drop_probability) {
            continue;
        }
        let q = signals.knee_angle_rad[k];
        let deflection = signals.exo_torque_nm[k] / spec.series_stiffness_nm_per_rad;
        let motor = spec.gear_ratio * (q - deflection);
        let t =
            k as f64 / spec.encoder_rate_hz + jitter.sample(rng).clamp(-q_step_limit, q_step_limit);
        let stamp_ns = start_ns + (t * 1e9).round() as u64;
        let message = JointState {
            header: Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: "exo".into(),
            },
            name: vec![KNEE_JOINT.into(), MOTOR_JOINT.into(), SPRING_JOINT.into()],
            position: vec![
                quantize(q, spec.knee_encoder_counts_per_rev),
                quantize(motor, spec.motor_encoder_counts_per_rev),
                quantize(deflection, spec.spring_encoder_counts_per_rev),
            ],
            velocity: vec![],
            effort: vec![],
        };
        let latency_ns = rng.random_range(150_000..900_000);
        messages.push(Outgoing {
            log_time: stamp_ns + latency_ns,
            channel: joint_channel,
            sequence: k as u32 + 1,
            payload: encode(&message, encoding).map_err(codec)?,
        });
    }

    // EMG in blocks from the ADC clock, which drifts against the encoder clock.
    let drift = 1.0 + rng.random_range(-20e-6..20e-6);
    let rail = (1i32 << (spec.emg_adc_bits - 1)) as f64;
    for (block, rows) in emg_volts.chunks(spec.emg_samples_per_message).enumerate() {
        if rng.random_bool(2.0 * spec.drop_probability) {
            continue;
        }
        let first = block * spec.emg_samples_per_message;
        let stamp_ns = start_ns + (first as f64 / spec.emg_rate_hz * drift * 1e9).round() as u64;
        let counts = rows
            .iter()
            .flat_map(|row| {
                row.iter().map(|v| {
                    (v / spec.emg_volts_per_count)
                        .round()
                        .clamp(-rail, rail - 1.0) as i16
                })
            })
            .collect();
        let message = EmgBatch {
            header: Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: "emg_amplifier".into(),
            },
            sample_rate_hz: spec.emg_rate_hz,
            channel_names: channel_names.to_vec(),
            volts_per_count: spec.emg_volts_per_count,
            counts,
        };
        // The block is complete only after its last sample.
        let block_ns = (rows.len() as f64 / spec.emg_rate_hz * 1e9) as u64;
        let latency_ns = rng.random_range(200_000..2_000_000);
        messages.push(Outgoing {
            log_time: stamp_ns + block_ns + latency_ns,
            channel: emg_channel,
            sequence: block as u32 + 1,
            payload: encode(&message, encoding).map_err(codec)?,
        });
    }

    // The exoskeleton's stiffness-control set-point.
    let every = (spec.encoder_rate_hz / spec.exo_command_rate_hz)
        .round()
        .max(1.0) as usize;
    for k in (0..signals.len()).step_by(every) {
        let stamp_ns = start_ns + (k as f64 / spec.encoder_rate_hz * 1e9).round() as u64;
        let message = Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: "equilibrium_rad,stiffness_nm_per_rad".into(),
                    size: 2,
                    stride: 2,
                }],
                data_offset: 0,
            },
            data: vec![
                signals.exo_equilibrium_rad[k],
                signals.exo_stiffness_nm_per_rad[k],
            ],
        };
        messages.push(Outgoing {
            log_time: stamp_ns + 100_000,
            channel: command_channel,
            sequence: (k / every) as u32 + 1,
            payload: encode(&message, encoding).map_err(codec)?,
        });
    }

    messages.sort_by_key(|m| (m.log_time, m.channel));
    for m in messages {
        writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: m.channel,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.log_time,
                },
                &m.payload,
            )
            .map_err(mcap_error)?;
    }
    writer.finish().map_err(mcap_error)?;
    Ok(())
}
