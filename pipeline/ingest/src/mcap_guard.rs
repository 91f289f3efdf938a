//! The guard between a damaged MCAP file and the `mcap` crate, which would otherwise take the
//! whole process down. Ingest must not crash on a bad file: it rejects or truncates the trial
//! and goes on with the others. Two failure modes, two guards:
//!
//! 1. **Aborts**: mcap 0.26 trusts length fields that a damaged file can make absurd, and then
//!    *allocates* them, which aborts the process (an allocation failure is not a catchable
//!    panic): the chunk's declared uncompressed size, and the length of a record inside the
//!    decompressed chunk (fuzz findings, `sans_io/linear_reader.rs:922`). So before a file is
//!    handed over, its top-level records are walked (MCAP spec: magic, then opcode u8, length
//!    u64 LE, body) and a Chunk (0x06: start and end time u64, uncompressed size u64,
//!    uncompressed CRC-32 u32, compression string, records u64 + bytes) is accepted only if it
//!    lies wholly inside the file, decompresses (same zstd / lz4 libraries as the crate) to
//!    exactly its declared size, matches its CRC when it has one, and holds records that tile
//!    its content ([`check_chunk`]). The first chunk that fails is where reading stops: a
//!    cut-off or damaged chunk is lost whole, as a compressed chunk must be. The walk stops
//!    quietly at a top-level record it cannot walk: judging that is the reader's job.
//! 2. **Panics**: on some corrupt record lengths the crate panics instead ([`contain_panic`]).
//!
//! The walk is sequential and cheap (no decompression); the chunks are then checked
//! independently, which lets the reader check them in parallel and decode the messages of each
//! from the content the check decompressed ([`messages_in`]): each chunk is decompressed once.

use std::io::Read;

/// The largest decompressed chunk ingest accepts. Loggers write chunks of a few MB (the mcap
/// writers default to 1–4 MiB); 1 GiB leaves ample room and keeps a corrupt length field from
/// becoming an allocation of terabytes.
pub(crate) const MAX_CHUNK_BYTES: u64 = 1 << 30;

const MAGIC: usize = 8;
const CHUNK: u8 = 0x06;
const MESSAGE: u8 = 0x05;

/// The chunk records of a file: where each starts and ends, in file order, up to where the
/// top-level walk stops.
#[derive(Debug, Default)]
pub(crate) struct ChunkRecords {
    /// (start, end) byte offsets of each whole chunk record (opcode to the end of its body).
    pub chunks: Vec<(usize, usize)>,
    /// A chunk record that runs past the end of the file: its offset. The walk stops there.
    pub cut_off_at: Option<usize>,
}

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        bytes.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        bytes.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}

/// Walks the top-level records from the magic on.
pub(crate) fn chunk_records(bytes: &[u8]) -> ChunkRecords {
    let mut records = ChunkRecords::default();
    let mut offset = MAGIC;
    while offset.checked_add(9).is_some_and(|e| e <= bytes.len()) {
        let opcode = bytes[offset];
        let Some(length) = u64_at(bytes, offset + 1) else {
            break;
        };
        let end = usize::try_from(length)
            .ok()
            .and_then(|l| offset.checked_add(9)?.checked_add(l));
        if opcode == CHUNK {
            match end.filter(|e| *e <= bytes.len()) {
                Some(end) => records.chunks.push((offset, end)),
                None => {
                    records.cut_off_at = Some(offset);
                    break;
                }
            }
        }
        match end {
            Some(e) if e <= bytes.len() => offset = e,
            _ => break,
        }
    }
    records
}

/// What the check of one chunk found.
#[derive(Debug)]
pub(crate) enum ChunkVerdict {
    /// Sound: its decompressed content.
    Sound(Vec<u8>),
    /// Corrupt, and why.
    Corrupt(String),
    /// A header the check cannot read, or a compression it does not know: the walk ends here,
    /// quietly (the reader judges what follows).
    Stop,
}

/// Checks the chunk record `bytes[start..end]`.
pub(crate) fn check_chunk(bytes: &[u8], start: usize, end: usize) -> ChunkVerdict {
    let header = || -> Option<(u64, u32, usize)> {
        Some((
            u64_at(bytes, start + 25)?,
            u32_at(bytes, start + 33)?,
            u32_at(bytes, start + 37)? as usize,
        ))
    };
    let Some((declared, crc, name_len)) = header() else {
        return ChunkVerdict::Stop;
    };
    if declared > MAX_CHUNK_BYTES {
        return ChunkVerdict::Corrupt(format!(
            "it declares {declared} bytes uncompressed, more than the {MAX_CHUNK_BYTES}-byte limit"
        ));
    }
    let name_at = start + 41;
    let Some(compression) = name_at
        .checked_add(name_len)
        .and_then(|e| bytes.get(name_at..e.min(end)))
    else {
        return ChunkVerdict::Corrupt("its compression name runs past the record".into());
    };
    let records_at = name_at + compression.len();
    let data = u64_at(bytes, records_at)
        .and_then(|l| usize::try_from(l).ok())
        .and_then(|l| (records_at + 8).checked_add(l))
        .filter(|e| *e <= end)
        .map(|e| &bytes[records_at + 8..e]);
    let Some(data) = data else {
        return ChunkVerdict::Corrupt("its records run past the record".into());
    };
    let mut content = Vec::with_capacity(declared as usize);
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
        _ => return ChunkVerdict::Stop,
    };
    if let Err(e) = decoded {
        return ChunkVerdict::Corrupt(format!("it does not decompress ({e})"));
    }
    if content.len() as u64 != declared {
        return ChunkVerdict::Corrupt(format!(
            "it decompresses to {} bytes, its header declares {declared}",
            content.len()
        ));
    }
    if crc != 0 && crc32fast::hash(&content) != crc {
        return ChunkVerdict::Corrupt("its content fails its CRC-32".into());
    }
    let mut inner = 0usize;
    while inner < content.len() {
        let record_end = content
            .get(inner + 1..inner + 9)
            .and_then(|b| usize::try_from(u64::from_le_bytes(b.try_into().ok()?)).ok())
            .and_then(|len| inner.checked_add(9)?.checked_add(len))
            .filter(|e| *e <= content.len());
        match record_end {
            Some(e) => inner = e,
            None => {
                return ChunkVerdict::Corrupt(format!(
                    "the record at byte {inner} of its content runs past its {} bytes",
                    content.len()
                ))
            }
        }
    }
    ChunkVerdict::Sound(content)
}

/// One Message record (MCAP spec, opcode 0x05) inside a chunk's content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MessageRecord<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// The Message records of a checked chunk's content, in order (other records skipped); `Err`
/// for a Message record too short for its fixed fields. The records tile the content (the check
/// holds them to it).
pub(crate) fn messages_in(
    content: &[u8],
) -> impl Iterator<Item = Result<MessageRecord<'_>, String>> {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        while at + 9 <= content.len() {
            let opcode = content[at];
            let length = u64_at(content, at + 1)? as usize;
            let body = content.get(at + 9..at + 9 + length)?;
            at += 9 + length;
            if opcode != MESSAGE {
                continue;
            }
            // channel id u16, sequence u32, log time u64, publish time u64, then the data.
            if body.len() < 22 {
                return Some(Err(format!(
                    "a message record of {} bytes, shorter than its 22-byte header",
                    body.len()
                )));
            }
            return Some(Ok(MessageRecord {
                channel_id: u16::from_le_bytes([body[0], body[1]]),
                sequence: u32_at(body, 2)?,
                log_time: u64_at(body, 6)?,
                publish_time: u64_at(body, 14)?,
                data: &body[22..],
            }));
        }
        None
    })
}

/// Runs `f`, turning a panic inside the `mcap` crate into an error message. mcap 0.26 (the newest)
/// panics on some corrupt record lengths inside a chunk (an unchecked `OPCODE_LEN_SIZE + len` in
/// its chunk reader, `sans_io/linear_reader.rs:543`; found by `fuzz/fuzz_targets/mcap_trial.rs`).
/// Ingest must not crash on a damaged file, so the panic is contained here; the default hook
/// still prints it to stderr.
pub(crate) fn contain_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        let detail = payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        format!("corrupt record: the MCAP reader failed on it: {detail}")
    })
}
