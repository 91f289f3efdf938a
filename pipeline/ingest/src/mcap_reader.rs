//! Reading one trial from an MCAP file of the exoskeleton logger layout (`schemas/README.md`).

use std::collections::BTreeMap;

use emgpipe_io::manifest::{Manifest, McapLayout, TimeSource, Trial};
use emgpipe_io::msgs::{
    decode, Float32MultiArray, Float64MultiArray, MessageEncoding, MultiArrayLayout,
};
use rayon::prelude::*;

use crate::checks::{clipping_warning, gaps_in_index, require_finite};
use crate::mcap_decode::Decoded;
use crate::mcap_guard::{check_chunk, chunk_records, contain_panic, messages_in, ChunkVerdict};
use crate::trial::{Clock, Findings, RawEmg, RawEncoder, RawTrial};
use crate::IngestError;

/// The EMG messages ingest understands, by schema name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EmgMessage {
    /// `emgpipe_msgs/msg/EmgBatch`: ADC counts with their scale and a header stamp.
    Batch,
    /// `std_msgs/msg/Float32MultiArray` / `Float64MultiArray`: volts, samples × channels (the
    /// manifest's channel order), no header, so timed by the log time of the first sample.
    Float32Array,
    Float64Array,
}

impl EmgMessage {
    fn from_schema(name: &str) -> Option<Self> {
        match name {
            "emgpipe_msgs/msg/EmgBatch" => Some(Self::Batch),
            "std_msgs/msg/Float32MultiArray" => Some(Self::Float32Array),
            "std_msgs/msg/Float64MultiArray" => Some(Self::Float64Array),
            _ => None,
        }
    }
}

/// A multi-array's data as a block of samples × channels, checked against its layout.
fn array_block(
    layout: &MultiArrayLayout,
    data: Vec<f64>,
    channels: &[String],
) -> Result<Vec<f64>, String> {
    let width = match layout.dim.as_slice() {
        [] => channels.len(),
        [_samples, c] => c.size as usize,
        dims => {
            return Err(format!(
                "a multi-array of {} dimensions; EMG needs samples × channels",
                dims.len()
            ))
        }
    };
    if width != channels.len() {
        return Err(format!(
            "{width} channels in the array, the manifest lists {}",
            channels.len()
        ));
    }
    let offset = layout.data_offset as usize;
    let data = data
        .get(offset..)
        .ok_or_else(|| format!("data_offset {offset} is beyond the {} values", data.len()))?;
    if width == 0 || data.len() % width != 0 {
        return Err(format!(
            "{} values is not a multiple of {width} channels",
            data.len()
        ));
    }
    Ok(data.to_vec())
}

/// A message as the decoder sees it: borrowed, so that decoding in parallel shares the
/// channel without touching its reference count (an `mcap::Message` holds an `Arc` whose
/// count two threads would bounce between their caches on every message).
struct Incoming<'a> {
    channel: &'a mcap::Channel<'a>,
    sequence: u32,
    log_time: u64,
    data: &'a [u8],
}

/// The messages of one checked chunk, or why it could not be read (not expected after the
/// check), with `decode`'s own error inside.
type ChunkMessages<E> = Result<Result<Decoded, E>, String>;

/// What the check of a file's chunks found, with the messages of the sound chunks that the
/// index reader wants, decoded from the content the check decompressed.
struct CheckedChunks<E> {
    /// (offset, record length including opcode and length prefix) of every chunk that passed,
    /// as a chunk index spells them.
    verified: std::collections::HashSet<(u64, u64)>,
    /// The first chunk that failed: byte offset and why.
    corrupt: Option<(usize, String)>,
    /// The decoded chunks, by their start offset, in file order.
    decoded: Vec<(u64, ChunkMessages<E>)>,
}

/// Checks every chunk of the file (see [`crate::mcap_guard`]) in parallel and, for each sound
/// chunk `wanted` names (by start offset), decodes its messages on `topics` with `decode` from the
/// content the check decompressed, so each chunk is decompressed once. The verdicts are taken in
/// file order, so the first failure is the one a sequential check would report.
fn check_and_decode<E: Send>(
    bytes: &[u8],
    summary: Option<&mcap::Summary>,
    wanted: &std::collections::HashSet<u64>,
    topics: &[&str],
    decode: &(dyn Fn(&mut Decoded, &Incoming<'_>) -> Result<(), E> + Sync),
) -> CheckedChunks<E> {
    enum Verdict<E> {
        Sound(Option<ChunkMessages<E>>),
        Corrupt(String),
        Stop,
    }
    let records = chunk_records(bytes);
    let verdicts: Vec<Verdict<E>> = records
        .chunks
        .par_iter()
        .map(|&(start, end)| match check_chunk(bytes, start, end) {
            ChunkVerdict::Sound(content) => Verdict::Sound(
                summary
                    .filter(|_| wanted.contains(&(start as u64)))
                    .map(|summary| decode_chunk(&content, summary, topics, decode)),
            ),
            ChunkVerdict::Corrupt(why) => Verdict::Corrupt(why),
            ChunkVerdict::Stop => Verdict::Stop,
        })
        .collect();
    let mut checked = CheckedChunks {
        verified: Default::default(),
        corrupt: None,
        decoded: Vec::new(),
    };
    for (&(start, end), verdict) in records.chunks.iter().zip(verdicts) {
        match verdict {
            Verdict::Sound(part) => {
                checked
                    .verified
                    .insert((start as u64, (end - start) as u64));
                if let Some(part) = part {
                    checked.decoded.push((start as u64, part));
                }
            }
            Verdict::Corrupt(why) => {
                checked.corrupt = Some((start, why));
                return checked;
            }
            Verdict::Stop => return checked,
        }
    }
    if let Some(offset) = records.cut_off_at {
        checked.corrupt = Some((offset, "it runs past the end of the file".into()));
    }
    checked
}

/// The messages on `topics` of one checked chunk's content, decoded in order.
fn decode_chunk<E>(
    content: &[u8],
    summary: &mcap::Summary,
    topics: &[&str],
    decode: &(dyn Fn(&mut Decoded, &Incoming<'_>) -> Result<(), E> + Sync),
) -> ChunkMessages<E> {
    let mut part = Decoded::default();
    for record in messages_in(content) {
        let record = record?;
        let channel = summary.channels.get(&record.channel_id).ok_or_else(|| {
            format!(
                "message {} is on channel {}, which the summary does not list",
                record.sequence, record.channel_id
            )
        })?;
        if !topics.contains(&channel.topic.as_str()) {
            continue;
        }
        let message = Incoming {
            channel,
            sequence: record.sequence,
            log_time: record.log_time,
            data: record.data,
        };
        if let Err(e) = decode(&mut part, &message) {
            return Ok(Err(e));
        }
    }
    Ok(Ok(part))
}

/// The start offsets of the chunks the summary's index says hold a message on `topics` (all
/// of its chunks when their message indexes are not written).
fn wanted_chunks(summary: &mcap::Summary, topics: &[&str]) -> std::collections::HashSet<u64> {
    let wanted: Vec<u16> = summary
        .channels
        .iter()
        .filter(|(_, c)| topics.contains(&c.topic.as_str()))
        .map(|(id, _)| *id)
        .collect();
    summary
        .chunk_indexes
        .iter()
        .filter(|chunk| {
            chunk.message_index_offsets.is_empty()
                || chunk
                    .message_index_offsets
                    .keys()
                    .any(|id| wanted.contains(id))
        })
        .map(|chunk| chunk.chunk_start_offset)
        .collect()
}

/// Decodes each message on `topics` into [`Decoded`] columns, in file order: from the chunks
/// [`check_and_decode`] decoded when the summary's chunk index is usable (every entry a checked
/// chunk), else by a linear scan, which also recovers the complete records of a file cut off
/// mid-record or mid-chunk (a logger that lost power); the chunk in flight is lost, because a
/// chunk is compressed as a whole. `Err(text)` is a file-level failure; `decode`'s own errors
/// come back inside `Ok` (the first in file order).
fn decode_messages<E>(
    bytes: &[u8],
    summary: Option<&mcap::Summary>,
    checked: CheckedChunks<E>,
    topics: &[&str],
    file: &str,
    findings: &mut Findings,
    decode: &(dyn Fn(&mut Decoded, &Incoming<'_>) -> Result<(), E> + Sync),
) -> Result<Result<Decoded, E>, String> {
    if let Some(summary) = summary {
        // The index may point anywhere; it is used only if every entry is a checked chunk.
        let unchecked = summary.chunk_indexes.iter().find(|c| {
            !checked
                .verified
                .contains(&(c.chunk_start_offset, c.chunk_length))
        });
        if let Some(c) = unchecked {
            findings.warnings.push(format!(
                "{file}: the chunk index is unusable (it points at byte {} where no checked chunk of {} bytes starts); read linearly instead",
                c.chunk_start_offset, c.chunk_length
            ));
        } else if !summary.chunk_indexes.is_empty() {
            // Every chunk was checked, so a failure here is not expected; it fails the trial
            // rather than mixing an indexed prefix with a linear re-read.
            let mut decoded = Decoded::default();
            for (_, part) in checked.decoded {
                match part.map_err(|e| format!("a checked chunk failed to read ({e})"))? {
                    Ok(part) => decoded.append(part),
                    Err(e) => return Ok(Err(e)),
                }
            }
            return Ok(Ok(decoded));
        }
    }
    let stream =
        mcap::MessageStream::new(bytes).map_err(|e| format!("not a readable MCAP file: {e}"))?;
    let mut read = 0usize;
    let mut decoded = Decoded::default();
    let mut failed: Option<E> = None;
    let scan = contain_panic(|| {
        for message in stream {
            match message {
                Ok(m) if topics.contains(&m.channel.topic.as_str()) => {
                    let message = Incoming {
                        channel: &m.channel,
                        sequence: m.sequence,
                        log_time: m.log_time,
                        data: &m.data,
                    };
                    if let Err(e) = decode(&mut decoded, &message) {
                        failed = Some(e);
                        return None;
                    }
                }
                Ok(_) => {}
                Err(e) => return Some(e.to_string()),
            }
            read += 1;
        }
        None
    });
    let broken = match scan {
        Ok(error) => error,
        Err(panic) => Some(panic),
    };
    match broken {
        Some(e) if read > 0 => findings.warnings.push(format!(
            "{file}: the file breaks off after message {read} ({e}); the {read} messages before it were kept"
        )),
        Some(e) => return Err(format!("no readable MCAP message: {e}")),
        None => {}
    }
    Ok(match failed {
        Some(e) => Err(e),
        None => Ok(decoded),
    })
}

/// The chunk pre-check on its own (for the throughput bench): the number of chunks that passed,
/// or the first that failed as (byte offset, why).
pub fn verify_chunks(bytes: &[u8]) -> Result<usize, (usize, String)> {
    let never = |_: &mut Decoded, _: &Incoming<'_>| -> Result<(), ()> { Ok(()) };
    let checked = check_and_decode(bytes, None, &Default::default(), &[], &never);
    match checked.corrupt {
        Some(bad) => Err(bad),
        None => Ok(checked.verified.len()),
    }
}

/// Decodes the EMG and joint-state topics of one MCAP file into a [`RawTrial`].
pub fn read_mcap_trial(
    bytes: &[u8],
    manifest: &Manifest,
    trial: &Trial,
) -> Result<RawTrial, IngestError> {
    let file = trial.path.clone();
    let layout: &McapLayout = IngestError::section(manifest.mcap.as_ref(), "mcap")?;
    let emg_rate_hz = manifest
        .sensors
        .required_emg_rate_hz()
        .map_err(|message| IngestError::Manifest { message })?;
    let at = |message: String| IngestError::trial(&file, &trial.id, message);
    let mut findings = Findings::default();
    let wanted = [layout.emg_topic.as_str(), layout.joint_state_topic.as_str()];
    let channel_names: Vec<String> = manifest.channels.iter().map(|c| c.name.clone()).collect();
    let handle = |decoded: &mut Decoded, message: &Incoming<'_>| -> Result<(), IngestError> {
        let topic = message.channel.topic.as_str();
        if topic != layout.emg_topic && topic != layout.joint_state_topic {
            return Ok(());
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
        let log_time = message.log_time as i128;
        let stamp_or_log_time = |stamp: i128| match layout.time_source {
            TimeSource::HeaderStamp => stamp,
            TimeSource::LogTime => log_time,
        };
        if topic == layout.emg_topic {
            let schema = message.channel.schema.as_ref().map(|s| s.name.as_str());
            let kind = schema.and_then(EmgMessage::from_schema).ok_or_else(|| {
                at(format!(
                    "topic {topic}: unknown schema {:?}; EMG is read from emgpipe_msgs/msg/EmgBatch, std_msgs/msg/Float32MultiArray or Float64MultiArray",
                    schema.unwrap_or("(none)")
                ))
            })?;
            match kind {
                EmgMessage::Batch => decoded
                    .push_emg_batch(message.data, encoding, stamp_or_log_time)
                    .map_err(where_)?,
                EmgMessage::Float32Array | EmgMessage::Float64Array => {
                    if layout.time_source == TimeSource::HeaderStamp {
                        return Err(at(format!(
                            "topic {topic} carries {} messages, which have no header stamp: set time_source = \"log_time\"",
                            schema.unwrap_or_default()
                        )));
                    }
                    let (array_layout, data) = if kind == EmgMessage::Float32Array {
                        let a: Float32MultiArray =
                            decode(message.data, encoding).map_err(where_)?;
                        (a.layout, a.data.iter().map(|v| *v as f64).collect())
                    } else {
                        let a: Float64MultiArray =
                            decode(message.data, encoding).map_err(where_)?;
                        (a.layout, a.data)
                    };
                    let volts = array_block(&array_layout, data, &channel_names).map_err(|e| {
                        at(format!(
                            "topic {topic}, message {} (log time {} ns): {e}",
                            message.sequence, message.log_time
                        ))
                    })?;
                    decoded.push_emg_volts(log_time, &channel_names, emg_rate_hz, &volts);
                }
            }
        } else {
            decoded
                .push_joint_state(message.data, encoding, stamp_or_log_time)
                .map_err(where_)?;
        }
        Ok(())
    };
    // A file's summary (footer and summary section; a file without one, cut off or written
    // without, is scanned) is read first, so that the chunk check can decode the chunks it
    // wants from the content it decompresses.
    let summary = contain_panic(|| mcap::Summary::read(bytes).ok().flatten())
        .ok()
        .flatten();
    let wanted_offsets = summary
        .as_ref()
        .map(|s| wanted_chunks(s, &wanted))
        .unwrap_or_default();
    let checked = check_and_decode(bytes, summary.as_ref(), &wanted_offsets, &wanted, &handle);
    // A corrupt chunk could make the mcap crate allocate absurd sizes (an abort, not a
    // catchable panic): then only what comes before it is read, as for a cut-off file.
    let (bytes, summary, checked) = match checked.corrupt.clone() {
        Some((offset, why)) => {
            findings.warnings.push(format!(
                "{file}: the chunk at byte {offset} is corrupt ({why}); only the records before it were read"
            ));
            let nothing = CheckedChunks {
                verified: Default::default(),
                corrupt: None,
                decoded: Vec::new(),
            };
            (&bytes[..offset], None, nothing)
        }
        None => (bytes, summary, checked),
    };
    let decoded = decode_messages(
        bytes,
        summary.as_ref(),
        checked,
        &wanted,
        &file,
        &mut findings,
        &handle,
    )
    .map_err(&at)??;
    if decoded.emg.is_empty() {
        return Err(at(format!(
            "no messages on the EMG topic {}",
            layout.emg_topic
        )));
    }
    if decoded.joints.is_empty() {
        return Err(at(format!(
            "no messages on the joint-state topic {}",
            layout.joint_state_topic
        )));
    }
    // Time order (stable: messages with equal stamps keep their file order).
    let mut emg_order: Vec<usize> = (0..decoded.emg.len()).collect();
    emg_order.sort_by_key(|&k| decoded.emg[k].time_ns);
    let mut joint_order: Vec<usize> = (0..decoded.joints.len()).collect();
    joint_order.sort_by_key(|&k| decoded.joints[k].time_ns);
    let origin_ns = decoded.emg[emg_order[0]]
        .time_ns
        .min(decoded.joints[joint_order[0]].time_ns);
    let mut emg = assemble_emg(&decoded, &emg_order, manifest, origin_ns).map_err(&at)?;
    let mut encoder =
        assemble_encoder(&decoded, &joint_order, layout, manifest, origin_ns).map_err(&at)?;
    let sign = trial.knee_angle_sign.unwrap_or(layout.knee_angle_sign);
    let offset = layout.knee_angle_offset_deg.to_radians();
    if sign != 1.0 || offset != 0.0 {
        for q in encoder.knee_angle_rad.iter_mut().flatten() {
            *q = sign * *q + offset;
        }
    }
    let emg_clock = gaps_in_index(&emg.clock);
    let encoder_clock = gaps_in_index(&encoder.clock);
    findings.emg_rate_hz = measured_rate(&emg.clock);
    findings.kinematics_rate_hz = measured_rate(&encoder.clock);
    findings.add_clock(&emg_clock, "EMG");
    findings.add_clock(&encoder_clock, "joint states");
    for (c, name) in emg.channels.iter().enumerate() {
        require_finite(&emg.values_v[c], name, &|k| {
            format!("t = {:.4} s", emg.clock.time_s[k])
        })
        .map_err(&at)?;
        if let Some(rail) = rails_v(manifest) {
            findings.warnings.extend(clipping_warning(
                &emg.values_v[c],
                rail,
                name,
                &emg.clock.time_s,
            ));
        }
    }
    emg.clock.rate_hz = emg_rate_hz;
    Ok(RawTrial::of_emg(trial, emg, encoder, findings))
}

fn assemble_emg(
    decoded: &Decoded,
    order: &[usize],
    manifest: &Manifest,
    origin_ns: i128,
) -> Result<RawEmg, String> {
    let first = &decoded.emg[order[0]];
    let names = decoded.layouts[first.layout].clone();
    let rate = manifest.sensors.required_emg_rate_hz()?;
    let width = names.len();
    let total: usize = decoded.emg.iter().map(|b| b.len).sum::<usize>() / width.max(1);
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
        clock: Clock::at(rate),
        values_v: Vec::new(),
    };
    let start_ns = first.time_ns;
    for (k, b) in order.iter().map(|&i| &decoded.emg[i]).enumerate() {
        if b.layout != first.layout {
            return Err(format!(
                "EMG message {k} has channels {:?}, the first had {names:?}",
                decoded.layouts[b.layout]
            ));
        }
        if (b.sample_rate_hz - rate).abs() > 1e-9 * rate {
            return Err(format!(
                "EMG message {k} declares {} Hz, the manifest {rate} Hz",
                b.sample_rate_hz
            ));
        }
        if width == 0 || b.len % width != 0 {
            return Err(format!(
                "EMG message {k}: {} samples is not a multiple of {width} channels",
                b.len
            ));
        }
    }
    // The clock columns and each channel's values are independent passes over the blocks:
    // built in parallel, each in block order.
    let blocks = || order.iter().map(|&i| &decoded.emg[i]);
    let clock = || {
        let (mut sample_index, mut time_s) = (Vec::with_capacity(total), Vec::with_capacity(total));
        for b in blocks() {
            let first_index = ((b.time_ns - start_ns) as f64 * 1e-9 * rate).round() as i64;
            let t0 = (b.time_ns - origin_ns) as f64 * 1e-9;
            for j in 0..b.len / width {
                sample_index.push(first_index + j as i64);
                time_s.push(t0 + j as f64 / rate);
            }
        }
        (sample_index, time_s)
    };
    let channel = |c: usize| {
        let mut column = Vec::with_capacity(total);
        for b in blocks() {
            let volts = &decoded.emg_volts[b.start..b.start + b.len];
            column.extend(volts.iter().skip(c).step_by(width));
        }
        column
    };
    let ((sample_index, time_s), values_v) = rayon::join(clock, || {
        (0..width).into_par_iter().map(channel).collect::<Vec<_>>()
    });
    emg.clock.sample_index = sample_index;
    emg.clock.time_s = time_s;
    emg.values_v = values_v;
    Ok(emg)
}

fn assemble_encoder(
    decoded: &Decoded,
    order: &[usize],
    layout: &McapLayout,
    manifest: &Manifest,
    origin_ns: i128,
) -> Result<RawEncoder, String> {
    let rate = manifest
        .sensors
        .encoder_rate_hz
        .ok_or("an MCAP dataset needs sensors.encoder_rate_hz")?;
    let start_ns = decoded.joints[order[0]].time_ns;
    let mut encoder = RawEncoder {
        clock: Clock::at(rate),
        ..RawEncoder::default()
    };
    let mut positions: BTreeMap<&str, &mut Vec<Option<f64>>> = BTreeMap::new();
    let (mut knee, mut motor, mut spring) = (Vec::new(), Vec::new(), Vec::new());
    let (mut hip, mut ankle) = (Vec::new(), Vec::new());
    positions.insert(layout.knee_joint.as_str(), &mut knee);
    positions.insert(layout.motor_joint.as_str(), &mut motor);
    positions.insert(layout.spring_joint.as_str(), &mut spring);
    // The second joints of Eq. 6's multi-joint geometry, where the manifest names them.
    let second = [&layout.hip_flexion_joint, &layout.ankle_angle_joint];
    for (name, column) in second.iter().zip([&mut hip, &mut ankle]) {
        if let Some(name) = name {
            if positions.insert(name.as_str(), column).is_some() {
                return Err(format!(
                    "mcap: joint {name:?} is named twice among the manifest's joints"
                ));
            }
        }
    }
    // Where each wanted joint sits in each distinct name list (looked up once per list, not
    // once per message).
    let slots: Vec<Vec<Option<usize>>> = decoded
        .layouts
        .iter()
        .map(|names| {
            positions
                .keys()
                .map(|joint| names.iter().position(|n| n == joint))
                .collect()
        })
        .collect();
    for (k, sample) in order.iter().map(|&i| &decoded.joints[i]).enumerate() {
        let names = &decoded.layouts[sample.layout];
        if names.len() != sample.len {
            return Err(format!(
                "joint state {k}: {} names but {} positions",
                names.len(),
                sample.len
            ));
        }
        encoder
            .clock
            .sample_index
            .push(((sample.time_ns - start_ns) as f64 * 1e-9 * rate).round() as i64);
        encoder
            .clock
            .time_s
            .push((sample.time_ns - origin_ns) as f64 * 1e-9);
        let values = &decoded.joint_positions[sample.start..sample.start + sample.len];
        for (column, slot) in positions.values_mut().zip(&slots[sample.layout]) {
            column.push(slot.map(|i| values[i]));
        }
    }
    let first_names = &decoded.layouts[decoded.joints[order[0]].layout];
    for ((name, key), column) in second
        .iter()
        .zip(["hip_flexion_joint", "ankle_angle_joint"])
        .zip([&hip, &ankle])
    {
        if let Some(name) = name {
            if column.iter().all(Option::is_none) {
                return Err(format!(
                    "no joint state has a joint {name:?} (mcap.{key}); the first has {first_names:?}"
                ));
            }
        }
    }
    encoder.knee_angle_rad = knee;
    encoder.motor_position_rad = motor;
    encoder.spring_deflection_rad = spring;
    encoder.second_joint_rad = [
        if layout.hip_flexion_joint.is_some() {
            hip
        } else {
            Vec::new()
        },
        if layout.ankle_angle_joint.is_some() {
            ankle
        } else {
            Vec::new()
        },
    ];
    encoder.knee_moment_nm = vec![None; encoder.clock.len()];
    Ok(encoder)
}

/// The ADC rails in volts at the ADC input: −2^(bits−1) and 2^(bits−1)−1 counts.
pub(crate) fn rails_v(manifest: &Manifest) -> Option<(f64, f64)> {
    let s = &manifest.sensors;
    let (per_count, half) = (
        s.emg_volts_per_count?,
        2f64.powi(s.emg_adc_bits? as i32 - 1),
    );
    Some((-half * per_count, (half - 1.0) * per_count))
}

/// Rate from the first and last sample (their indices count dropped samples).
fn measured_rate(clock: &Clock) -> Option<f64> {
    let (i0, i1) = (*clock.sample_index.first()?, *clock.sample_index.last()?);
    let span = clock.time_s.last()? - clock.time_s.first()?;
    (i1 > i0 && span > 0.0).then(|| (i1 - i0) as f64 / span)
}
