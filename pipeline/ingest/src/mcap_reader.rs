//! Reading one trial from an MCAP file of the exoskeleton logger layout (`schemas/README.md`).

use std::collections::BTreeMap;

use emgpipe_io::manifest::{Manifest, McapLayout, TimeSource, Trial};
use emgpipe_io::msgs::{decode, EmgBatch, JointState, MessageEncoding};

use crate::trial::{RawEmg, RawEncoder, RawTrial};
use crate::IngestError;

struct StampedBatch {
    time_ns: i128,
    batch: EmgBatch,
}

/// Decodes the EMG and joint-state topics of one MCAP file into a [`RawTrial`].
pub fn read_mcap_trial(
    bytes: &[u8],
    manifest: &Manifest,
    trial: &Trial,
) -> Result<RawTrial, IngestError> {
    let file = trial.path.clone();
    let layout: &McapLayout = manifest
        .mcap
        .as_ref()
        .ok_or_else(|| IngestError::Manifest {
            message: "format is mcap but the manifest has no [mcap] section".into(),
        })?;
    let at = |message: String| IngestError::Trial {
        file: file.clone(),
        trial: trial.id.clone(),
        message,
    };
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| at(format!("not a readable MCAP file: {e}")))?;
    let mut batches = Vec::new();
    let mut joints: Vec<(i128, JointState)> = Vec::new();
    for (index, message) in stream.enumerate() {
        let message = message.map_err(|e| at(format!("MCAP record after message {index}: {e}")))?;
        let topic = message.channel.topic.as_str();
        if topic != layout.emg_topic && topic != layout.joint_state_topic {
            continue;
        }
        let encoding =
            MessageEncoding::parse(&message.channel.message_encoding).ok_or_else(|| {
                at(format!(
                    "topic {topic}: unsupported message encoding {:?}",
                    message.channel.message_encoding
                ))
            })?;
        let where_ = |e: emgpipe_io::msgs::CodecError| {
            at(format!(
                "topic {topic}, message {} (log time {} ns): {e}",
                message.sequence, message.log_time
            ))
        };
        if topic == layout.emg_topic {
            let batch: EmgBatch = decode(&message.data, encoding).map_err(where_)?;
            let time_ns = match layout.time_source {
                TimeSource::HeaderStamp => batch.header.stamp.to_nanos(),
                TimeSource::LogTime => message.log_time as i128,
            };
            batches.push(StampedBatch { time_ns, batch });
        } else {
            let state: JointState = decode(&message.data, encoding).map_err(where_)?;
            let time_ns = match layout.time_source {
                TimeSource::HeaderStamp => state.header.stamp.to_nanos(),
                TimeSource::LogTime => message.log_time as i128,
            };
            joints.push((time_ns, state));
        }
    }
    if batches.is_empty() {
        return Err(at(format!(
            "no messages on the EMG topic {}",
            layout.emg_topic
        )));
    }
    if joints.is_empty() {
        return Err(at(format!(
            "no messages on the joint-state topic {}",
            layout.joint_state_topic
        )));
    }
    batches.sort_by_key(|b| b.time_ns);
    joints.sort_by_key(|j| j.0);
    let origin_ns = batches[0].time_ns.min(joints[0].0);
    let emg = assemble_emg(&batches, manifest, origin_ns).map_err(&at)?;
    let encoder = assemble_encoder(&joints, layout, manifest, origin_ns).map_err(&at)?;
    Ok(RawTrial {
        subject_id: trial.subject.clone(),
        trial_id: trial.id.clone(),
        emg,
        encoder,
    })
}

fn assemble_emg(
    batches: &[StampedBatch],
    manifest: &Manifest,
    origin_ns: i128,
) -> Result<RawEmg, String> {
    let first = &batches[0].batch;
    let names = first.channel_names.clone();
    let rate = manifest.sensors.emg_rate_hz;
    let mut emg = RawEmg {
        channels: names.clone(),
        muscles: names
            .iter()
            .map(|n| {
                manifest
                    .channels
                    .iter()
                    .find(|c| &c.name == n)
                    .and_then(|c| c.muscle.clone())
            })
            .collect(),
        rate_hz: rate,
        sample_index: Vec::new(),
        time_s: Vec::new(),
        values_v: vec![Vec::new(); names.len()],
    };
    let start_ns = batches[0].time_ns;
    for (k, b) in batches.iter().enumerate() {
        if b.batch.channel_names != names {
            return Err(format!(
                "EMG message {k} has channels {:?}, the first had {names:?}",
                b.batch.channel_names
            ));
        }
        if (b.batch.sample_rate_hz - rate).abs() > 1e-9 * rate {
            return Err(format!(
                "EMG message {k} declares {} Hz, the manifest {rate} Hz",
                b.batch.sample_rate_hz
            ));
        }
        if b.batch.counts.len() % names.len() != 0 {
            return Err(format!(
                "EMG message {k}: {} counts is not a multiple of {} channels",
                b.batch.counts.len(),
                names.len()
            ));
        }
        let first_index = ((b.time_ns - start_ns) as f64 * 1e-9 * rate).round() as i64;
        let t0 = (b.time_ns - origin_ns) as f64 * 1e-9;
        for (j, sample) in b.batch.counts.chunks(names.len()).enumerate() {
            emg.sample_index.push(first_index + j as i64);
            emg.time_s.push(t0 + j as f64 / rate);
            for (c, &count) in sample.iter().enumerate() {
                emg.values_v[c].push(count as f64 * b.batch.volts_per_count);
            }
        }
    }
    Ok(emg)
}

fn assemble_encoder(
    joints: &[(i128, JointState)],
    layout: &McapLayout,
    manifest: &Manifest,
    origin_ns: i128,
) -> Result<RawEncoder, String> {
    let rate = manifest
        .sensors
        .encoder_rate_hz
        .ok_or("an MCAP dataset needs sensors.encoder_rate_hz")?;
    let start_ns = joints[0].0;
    let mut encoder = RawEncoder {
        rate_hz: rate,
        ..RawEncoder::default()
    };
    let mut positions: BTreeMap<&str, &mut Vec<Option<f64>>> = BTreeMap::new();
    let (mut knee, mut motor, mut spring) = (Vec::new(), Vec::new(), Vec::new());
    positions.insert(layout.knee_joint.as_str(), &mut knee);
    positions.insert(layout.motor_joint.as_str(), &mut motor);
    positions.insert(layout.spring_joint.as_str(), &mut spring);
    for (k, (time_ns, state)) in joints.iter().enumerate() {
        if state.name.len() != state.position.len() {
            return Err(format!(
                "joint state {k}: {} names but {} positions",
                state.name.len(),
                state.position.len()
            ));
        }
        encoder
            .sample_index
            .push(((time_ns - start_ns) as f64 * 1e-9 * rate).round() as i64);
        encoder.time_s.push((time_ns - origin_ns) as f64 * 1e-9);
        for (joint, column) in positions.iter_mut() {
            let value = state
                .name
                .iter()
                .position(|n| n == joint)
                .map(|i| state.position[i]);
            column.push(value);
        }
    }
    encoder.knee_angle_rad = knee;
    encoder.motor_position_rad = motor;
    encoder.spring_deflection_rad = spring;
    Ok(encoder)
}
