//! Reading one trial from an MCAP file of the exoskeleton logger layout (`schemas/README.md`).

use std::collections::BTreeMap;

use emgpipe_io::manifest::{Manifest, McapLayout, TimeSource, Trial};
use emgpipe_io::msgs::{
    decode, EmgBatch, Float32MultiArray, Float64MultiArray, JointState, MessageEncoding,
    MultiArrayLayout,
};

use crate::checks::{clipping_warning, gaps_in_index, require_finite};
use crate::trial::{Findings, RawEmg, RawEncoder, RawTrial};
use crate::IngestError;

/// One block of EMG samples, whatever message carried it.
struct StampedBatch {
    time_ns: i128,
    channel_names: Vec<String>,
    sample_rate_hz: f64,
    /// Sample-major volts: all channels of sample 0, then sample 1, …
    volts: Vec<f64>,
}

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

/// Hands each message on `topics` to `visit`, in file order, as it is read (so a long file is
/// never held decoded twice): through the summary's chunk index when the file has one and every
/// index entry points at a checked chunk (chunks without a message on those topics are not read
/// again here; the safety check of [`check_chunks`] has already decompressed every chunk once),
/// else by a linear scan, which also recovers the complete records of a file cut
/// off mid-record or mid-chunk (a logger that lost power); the chunk in flight is lost, because a
/// chunk is compressed as a whole. `Err(text)` is a file-level failure; `visit`'s own errors come
/// back inside `Ok`.
fn visit_messages<'a, E>(
    bytes: &'a [u8],
    summary: Option<&'a mcap::Summary>,
    verified_chunks: &std::collections::HashSet<(u64, u64)>,
    topics: &[&str],
    file: &str,
    findings: &mut Findings,
    visit: &mut dyn FnMut(mcap::Message<'a>) -> Result<(), E>,
) -> Result<Result<(), E>, String> {
    if let Some(summary) = summary {
        // The index may point anywhere; it is used only if every entry is a checked chunk.
        let unchecked = summary
            .chunk_indexes
            .iter()
            .find(|c| !verified_chunks.contains(&(c.chunk_start_offset, c.chunk_length)));
        if let Some(c) = unchecked {
            findings.warnings.push(format!(
                "{file}: the chunk index is unusable (it points at byte {} where no checked chunk of {} bytes starts); read linearly instead",
                c.chunk_start_offset, c.chunk_length
            ));
        } else if !summary.chunk_indexes.is_empty() {
            let wanted: Vec<u16> = summary
                .channels
                .iter()
                .filter(|(_, c)| topics.contains(&c.topic.as_str()))
                .map(|(id, _)| *id)
                .collect();
            let mut chunks: Vec<_> = summary.chunk_indexes.iter().collect();
            chunks.sort_by_key(|c| c.chunk_start_offset);
            // Every chunk was checked, so a failure here is not expected; it fails the trial
            // rather than mixing an indexed prefix with a linear re-read.
            let indexed = contain_panic(|| -> Result<Result<(), E>, String> {
                for chunk in chunks {
                    let relevant = chunk.message_index_offsets.is_empty()
                        || chunk
                            .message_index_offsets
                            .keys()
                            .any(|id| wanted.contains(id));
                    if !relevant {
                        continue;
                    }
                    for message in summary
                        .stream_chunk(bytes, chunk)
                        .map_err(|e| e.to_string())?
                    {
                        let message = message.map_err(|e| e.to_string())?;
                        if topics.contains(&message.channel.topic.as_str()) {
                            if let Err(e) = visit(message) {
                                return Ok(Err(e));
                            }
                        }
                    }
                }
                Ok(Ok(()))
            });
            return match indexed {
                Ok(Ok(result)) => Ok(result),
                Ok(Err(e)) => Err(format!("a checked chunk failed to read ({e})")),
                Err(panic) => Err(format!("a checked chunk failed to read ({panic})")),
            };
        }
    }
    let stream =
        mcap::MessageStream::new(bytes).map_err(|e| format!("not a readable MCAP file: {e}"))?;
    let mut read = 0usize;
    let mut visited: Result<(), E> = Ok(());
    let scan = contain_panic(|| {
        for message in stream {
            match message {
                Ok(m) if topics.contains(&m.channel.topic.as_str()) => {
                    if let Err(e) = visit(m) {
                        visited = Err(e);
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
    Ok(visited)
}

/// The largest decompressed chunk ingest accepts. Loggers write chunks of a few MB (the mcap
/// writers default to 1–4 MiB); 1 GiB leaves ample room and keeps a corrupt length field from
/// becoming an allocation of terabytes.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The first chunk the `mcap` crate could not read safely, as (byte offset, why).
///
/// mcap 0.26 trusts length fields that a damaged file can make absurd, and then *allocates*
/// them, which aborts the process (an allocation failure is not a catchable panic): the chunk's
/// declared uncompressed size, and the length of a record inside the decompressed chunk (fuzz
/// findings, `sans_io/linear_reader.rs:922`). So before handing a file over, walk its top-level
/// records (MCAP spec: magic, then opcode u8, length u64 LE, body) and accept a Chunk (0x06:
/// start and end time u64, uncompressed size u64, uncompressed CRC-32 u32, compression string,
/// records u64 + bytes) only if it lies wholly inside the file, decompresses (same zstd / lz4
/// libraries as the crate) to exactly its declared size, matches its CRC when it has one, and
/// holds records that tile its content. A chunk that fails is where reading stops: a cut-off or
/// damaged chunk is lost whole, as a compressed chunk must be. Costs one extra decompression per
/// chunk (measured in the ingest bench). Stops quietly at a top-level record it cannot walk:
/// judging that is the reader's job.
/// What the pre-check of an MCAP file's chunks found.
#[derive(Debug, Default)]
struct ChunkCheck {
    /// (offset, record length including opcode and length prefix) of every chunk that passed,
    /// as a chunk index spells them.
    verified: std::collections::HashSet<(u64, u64)>,
    /// The first chunk that failed: byte offset and why.
    corrupt: Option<(usize, String)>,
}

/// The chunk pre-check on its own (for the throughput bench): the number of chunks that passed,
/// or the first that failed as (byte offset, why).
pub fn verify_chunks(bytes: &[u8]) -> Result<usize, (usize, String)> {
    let check = check_chunks(bytes);
    match check.corrupt {
        Some(bad) => Err(bad),
        None => Ok(check.verified.len()),
    }
}

fn check_chunks(bytes: &[u8]) -> ChunkCheck {
    let mut check = ChunkCheck::default();
    check.corrupt = first_corrupt_chunk(bytes, &mut check.verified);
    check
}

fn first_corrupt_chunk(
    bytes: &[u8],
    verified: &mut std::collections::HashSet<(u64, u64)>,
) -> Option<(usize, String)> {
    use std::io::Read;
    const MAGIC: usize = 8;
    const CHUNK: u8 = 0x06;
    let u64_at = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            bytes.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    let u32_at = |at: usize| -> Option<u32> {
        Some(u32::from_le_bytes(
            bytes.get(at..at.checked_add(4)?)?.try_into().ok()?,
        ))
    };
    let mut offset = MAGIC;
    while offset.checked_add(9)? <= bytes.len() {
        let opcode = bytes[offset];
        let length = u64_at(offset + 1)?;
        let end = usize::try_from(length)
            .ok()
            .and_then(|l| offset.checked_add(9)?.checked_add(l));
        if opcode == CHUNK {
            let Some(end) = end.filter(|e| *e <= bytes.len()) else {
                return Some((offset, "it runs past the end of the file".into()));
            };
            let corrupt = |why: String| Some((offset, why));
            let declared = u64_at(offset + 25)?;
            if declared > MAX_CHUNK_BYTES {
                return corrupt(format!(
                    "it declares {declared} bytes uncompressed, more than the {MAX_CHUNK_BYTES}-byte limit"
                ));
            }
            let crc = u32_at(offset + 33)?;
            let name_len = u32_at(offset + 37)? as usize;
            let name_at = offset + 41;
            let Some(compression) = name_at
                .checked_add(name_len)
                .and_then(|e| bytes.get(name_at..e.min(end)))
            else {
                return corrupt("its compression name runs past the record".into());
            };
            let records_at = name_at + compression.len();
            let data = u64_at(records_at)
                .and_then(|l| usize::try_from(l).ok())
                .and_then(|l| (records_at + 8).checked_add(l))
                .filter(|e| *e <= end)
                .map(|e| &bytes[records_at + 8..e]);
            let Some(data) = data else {
                return corrupt("its records run past the record".into());
            };
            let mut content = Vec::new();
            let limit = declared + 1;
            let decoded = match compression {
                b"" => {
                    content.extend_from_slice(data);
                    Ok(())
                }
                b"zstd" => zstd::stream::read::Decoder::new(data)
                    .and_then(|d| d.take(limit).read_to_end(&mut content))
                    .map(|_| ()),
                b"lz4" => lz4::Decoder::new(data)
                    .and_then(|d| d.take(limit).read_to_end(&mut content))
                    .map(|_| ()),
                // Unknown compressions are the reader's to report.
                _ => return None,
            };
            if let Err(e) = decoded {
                return corrupt(format!("it does not decompress ({e})"));
            }
            if content.len() as u64 != declared {
                return corrupt(format!(
                    "it decompresses to {} bytes, its header declares {declared}",
                    content.len()
                ));
            }
            if crc != 0 && crc32fast::hash(&content) != crc {
                return corrupt("its content fails its CRC-32".into());
            }
            let mut inner = 0usize;
            verified.insert((offset as u64, (end - offset) as u64));
            while inner < content.len() {
                let record_end = content
                    .get(inner + 1..inner + 9)
                    .and_then(|b| usize::try_from(u64::from_le_bytes(b.try_into().ok()?)).ok())
                    .and_then(|len| inner.checked_add(9)?.checked_add(len))
                    .filter(|e| *e <= content.len());
                match record_end {
                    Some(e) => inner = e,
                    None => {
                        return corrupt(format!(
                            "the record at byte {inner} of its content runs past its {} bytes",
                            content.len()
                        ))
                    }
                }
            }
        }
        match end {
            Some(e) if e <= bytes.len() => offset = e,
            _ => break,
        }
    }
    None
}

/// Runs `f`, turning a panic inside the `mcap` crate into an error message. mcap 0.26 (the newest)
/// panics on some corrupt record lengths inside a chunk (an unchecked `OPCODE_LEN_SIZE + len` in
/// its chunk reader, `sans_io/linear_reader.rs:543`; found by `fuzz/fuzz_targets/mcap_trial.rs`).
/// Ingest must not crash on a damaged file, so the panic is contained here; the default hook
/// still prints it to stderr.
fn contain_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        let detail = payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        format!("corrupt record: the MCAP reader failed on it: {detail}")
    })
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
    let mut batches = Vec::new();
    let mut joints: Vec<(i128, JointState)> = Vec::new();
    let mut findings = Findings::default();
    let wanted = [layout.emg_topic.as_str(), layout.joint_state_topic.as_str()];
    // A corrupt chunk could make the mcap crate allocate absurd sizes (an abort, not a catchable
    // panic): read only what comes before it, as for a cut-off file.
    let chunks = check_chunks(bytes);
    let (bytes, summary) = match chunks.corrupt.clone() {
        Some((offset, why)) => {
            findings.warnings.push(format!(
                "{file}: the chunk at byte {offset} is corrupt ({why}); only the records before it were read"
            ));
            (&bytes[..offset], None)
        }
        // A file without a readable summary (no footer: cut off, or written without one) is scanned.
        None => (bytes, mcap::Summary::read(bytes).ok().flatten()),
    };
    let mut handle = |message: mcap::Message<'_>| -> Result<(), IngestError> {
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
        if topic == layout.emg_topic {
            let schema = message.channel.schema.as_ref().map(|s| s.name.as_str());
            let kind = schema.and_then(EmgMessage::from_schema).ok_or_else(|| {
                at(format!(
                    "topic {topic}: unknown schema {:?}; EMG is read from emgpipe_msgs/msg/EmgBatch, std_msgs/msg/Float32MultiArray or Float64MultiArray",
                    schema.unwrap_or("(none)")
                ))
            })?;
            let block = match kind {
                EmgMessage::Batch => {
                    let batch: EmgBatch = decode(&message.data, encoding).map_err(where_)?;
                    StampedBatch {
                        time_ns: match layout.time_source {
                            TimeSource::HeaderStamp => batch.header.stamp.to_nanos(),
                            TimeSource::LogTime => message.log_time as i128,
                        },
                        volts: batch
                            .counts
                            .iter()
                            .map(|c| *c as f64 * batch.volts_per_count)
                            .collect(),
                        channel_names: batch.channel_names,
                        sample_rate_hz: batch.sample_rate_hz,
                    }
                }
                EmgMessage::Float32Array | EmgMessage::Float64Array => {
                    if layout.time_source == TimeSource::HeaderStamp {
                        return Err(at(format!(
                            "topic {topic} carries {} messages, which have no header stamp: set time_source = \"log_time\"",
                            schema.unwrap_or_default()
                        )));
                    }
                    let (array_layout, data) = if kind == EmgMessage::Float32Array {
                        let a: Float32MultiArray =
                            decode(&message.data, encoding).map_err(where_)?;
                        (a.layout, a.data.iter().map(|v| *v as f64).collect())
                    } else {
                        let a: Float64MultiArray =
                            decode(&message.data, encoding).map_err(where_)?;
                        (a.layout, a.data)
                    };
                    let names: Vec<String> =
                        manifest.channels.iter().map(|c| c.name.clone()).collect();
                    let volts = array_block(&array_layout, data, &names).map_err(|e| {
                        at(format!(
                            "topic {topic}, message {} (log time {} ns): {e}",
                            message.sequence, message.log_time
                        ))
                    })?;
                    StampedBatch {
                        time_ns: message.log_time as i128,
                        channel_names: names,
                        sample_rate_hz: manifest.sensors.emg_rate_hz,
                        volts,
                    }
                }
            };
            batches.push(block);
        } else {
            let state: JointState = decode(&message.data, encoding).map_err(where_)?;
            let time_ns = match layout.time_source {
                TimeSource::HeaderStamp => state.header.stamp.to_nanos(),
                TimeSource::LogTime => message.log_time as i128,
            };
            joints.push((time_ns, state));
        }
        Ok(())
    };
    visit_messages(
        bytes,
        summary.as_ref(),
        &chunks.verified,
        &wanted,
        &file,
        &mut findings,
        &mut handle,
    )
    .map_err(&at)??;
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
    let mut emg = assemble_emg(&batches, manifest, origin_ns).map_err(&at)?;
    let mut encoder = assemble_encoder(&joints, layout, manifest, origin_ns).map_err(&at)?;
    let sign = trial.knee_angle_sign.unwrap_or(layout.knee_angle_sign);
    let offset = layout.knee_angle_offset_deg.to_radians();
    if sign != 1.0 || offset != 0.0 {
        for q in encoder.knee_angle_rad.iter_mut().flatten() {
            *q = sign * *q + offset;
        }
    }
    let emg_clock = gaps_in_index(&emg.sample_index, &emg.time_s, emg.rate_hz);
    let encoder_clock = gaps_in_index(&encoder.sample_index, &encoder.time_s, encoder.rate_hz);
    findings.emg_rate_hz = measured_rate(&emg.sample_index, &emg.time_s);
    findings.kinematics_rate_hz = measured_rate(&encoder.sample_index, &encoder.time_s);
    findings.add_clock(&emg_clock, "EMG");
    findings.add_clock(&encoder_clock, "joint states");
    for (c, name) in emg.channels.iter().enumerate() {
        require_finite(&emg.values_v[c], name, &|k| {
            format!("t = {:.4} s", emg.time_s[k])
        })
        .map_err(&at)?;
        if let Some(rail) = rails_v(manifest) {
            findings
                .warnings
                .extend(clipping_warning(&emg.values_v[c], rail, name, &emg.time_s));
        }
    }
    emg.rate_hz = manifest.sensors.emg_rate_hz;
    Ok(RawTrial {
        subject_id: trial.subject.clone(),
        trial_id: trial.id.clone(),
        emg,
        encoder,
        envelope: None,
        findings,
    })
}

fn assemble_emg(
    batches: &[StampedBatch],
    manifest: &Manifest,
    origin_ns: i128,
) -> Result<RawEmg, String> {
    let names = batches[0].channel_names.clone();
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
        if b.channel_names != names {
            return Err(format!(
                "EMG message {k} has channels {:?}, the first had {names:?}",
                b.channel_names
            ));
        }
        if (b.sample_rate_hz - rate).abs() > 1e-9 * rate {
            return Err(format!(
                "EMG message {k} declares {} Hz, the manifest {rate} Hz",
                b.sample_rate_hz
            ));
        }
        if names.is_empty() || b.volts.len() % names.len() != 0 {
            return Err(format!(
                "EMG message {k}: {} samples is not a multiple of {} channels",
                b.volts.len(),
                names.len()
            ));
        }
        let first_index = ((b.time_ns - start_ns) as f64 * 1e-9 * rate).round() as i64;
        let t0 = (b.time_ns - origin_ns) as f64 * 1e-9;
        for (j, sample) in b.volts.chunks(names.len()).enumerate() {
            emg.sample_index.push(first_index + j as i64);
            emg.time_s.push(t0 + j as f64 / rate);
            for (c, &v) in sample.iter().enumerate() {
                emg.values_v[c].push(v);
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
    for ((name, key), column) in second
        .iter()
        .zip(["hip_flexion_joint", "ankle_angle_joint"])
        .zip([&hip, &ankle])
    {
        if let Some(name) = name {
            if column.iter().all(Option::is_none) {
                return Err(format!(
                    "no joint state has a joint {name:?} (mcap.{key}); the first has {:?}",
                    joints[0].1.name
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
    encoder.knee_moment_nm = vec![None; encoder.time_s.len()];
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
fn measured_rate(sample_index: &[i64], time_s: &[f64]) -> Option<f64> {
    let (i0, i1) = (*sample_index.first()?, *sample_index.last()?);
    let span = time_s.last()? - time_s.first()?;
    (i1 > i0 && span > 0.0).then(|| (i1 - i0) as f64 / span)
}
