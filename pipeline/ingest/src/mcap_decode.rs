//! The EMG and joint-state messages of an MCAP file (or of one of its chunks), decoded into
//! compact columns: one flat buffer of values per topic and one small record per message.
//!
//! A long log is millions of messages (an hour at 2 kHz in 40-sample blocks is 180 000 EMG and
//! 3.6 M joint-state messages), so nothing here allocates per message once the buffers have
//! grown: the channel and joint names of a message are compared in place with the last layout
//! seen and stored once per distinct layout, the counts are scaled straight into the flat
//! buffer, and the velocities and efforts of a joint state (which ingest does not use) are
//! checked and skipped. Holding each message as its own struct with its own vectors made the
//! decode slower per byte the longer the file (allocator and page-fault work growing with the
//! heap).
//!
//! Chunks decode independently ([`Decoded::append`] merges them in file order), which is what
//! lets [`crate::mcap_reader`] decode them in parallel with the same result as in sequence.

use emgpipe_io::cdr::{CdrError, CdrReader};
use emgpipe_io::msgs::MessageEncoding;

/// One EMG message: where its values sit in [`Decoded::emg_volts`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EmgBlock {
    pub time_ns: i128,
    /// Index into [`Decoded::layouts`]: the message's channel names.
    pub layout: usize,
    pub sample_rate_hz: f64,
    /// Sample-major volts `emg_volts[start..start + len]`.
    pub start: usize,
    pub len: usize,
}

/// One joint-state message: its names (a layout) and its positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointSample {
    pub time_ns: i128,
    pub layout: usize,
    /// `joint_positions[start..start + len]`.
    pub start: usize,
    pub len: usize,
}

/// Decoded messages in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Decoded {
    /// The distinct name lists (EMG channels, joint names), in order of first appearance.
    pub layouts: Vec<Vec<String>>,
    pub emg: Vec<EmgBlock>,
    pub emg_volts: Vec<f64>,
    pub joints: Vec<JointSample>,
    pub joint_positions: Vec<f64>,
    /// The layout the last message used: the one the next is compared with first.
    last_layout: Option<usize>,
}

/// A `std_msgs/Header` read from CDR: its stamp in nanoseconds (the frame id checked, not kept).
fn read_header_stamp(r: &mut CdrReader<'_>) -> Result<i128, CdrError> {
    let sec = r.i32()?;
    let nanosec = r.u32()?;
    r.str()?;
    Ok(emgpipe_io::msgs::Time { sec, nanosec }.to_nanos())
}

impl Decoded {
    /// The layout the last message used.
    pub(crate) fn last_layout(&self) -> Option<usize> {
        self.last_layout
    }

    /// The index of `names` among the layouts, added if new.
    pub(crate) fn layout_of(&mut self, names: Vec<String>) -> usize {
        let index = match self.layouts.iter().position(|l| *l == names) {
            Some(i) => i,
            None => {
                self.layouts.push(names);
                self.layouts.len() - 1
            }
        };
        self.last_layout = Some(index);
        index
    }

    /// Reads a CDR sequence of strings and returns its layout: compared in place with the last
    /// layout (no allocation when equal, the usual case), materialized only when it differs.
    fn read_layout(&mut self, r: &mut CdrReader<'_>) -> Result<usize, CdrError> {
        let start = r.clone();
        let n = r.strings_len()?;
        if let Some(last) = self.last_layout {
            let names = &self.layouts[last];
            let mut same = names.len() == n;
            for i in 0..n {
                let name = r.str()?;
                same &= names.get(i).is_some_and(|known| known == name);
            }
            if same {
                return Ok(last);
            }
        } else {
            for _ in 0..n {
                r.str()?;
            }
        }
        let mut again = start;
        let names = again.strings()?;
        Ok(self.layout_of(names))
    }

    /// Decodes an `emgpipe_msgs/msg/EmgBatch`; `time` picks its stamp (header or log time).
    pub fn push_emg_batch(
        &mut self,
        data: &[u8],
        encoding: MessageEncoding,
        time: impl FnOnce(i128) -> i128,
    ) -> Result<(), emgpipe_io::msgs::CodecError> {
        let start = self.emg_volts.len();
        match encoding {
            MessageEncoding::Cdr => {
                // The fields in EmgBatch's CDR order: header (stamp, frame_id), rate,
                // channel names, scale, counts.
                let mut r = CdrReader::new(data)?;
                let stamp = read_header_stamp(&mut r)?;
                let sample_rate_hz = r.f64()?;
                let layout = self.read_layout(&mut r)?;
                let volts_per_count = r.f64()?;
                let len = r.i16s_scaled_into(volts_per_count, &mut self.emg_volts)?;
                self.emg.push(EmgBlock {
                    time_ns: time(stamp),
                    layout,
                    sample_rate_hz,
                    start,
                    len,
                });
            }
            MessageEncoding::Json => self.push_emg_json(data, time)?,
        }
        Ok(())
    }

    /// A block of volts that was decoded elsewhere (the multi-array messages), with its names.
    pub fn push_emg_volts(
        &mut self,
        time_ns: i128,
        names: &[String],
        sample_rate_hz: f64,
        volts: &[f64],
    ) {
        let layout = match self.last_layout {
            Some(last) if self.layouts[last] == names => last,
            _ => self.layout_of(names.to_vec()),
        };
        let start = self.emg_volts.len();
        self.emg_volts.extend_from_slice(volts);
        self.emg.push(EmgBlock {
            time_ns,
            layout,
            sample_rate_hz,
            start,
            len: volts.len(),
        });
    }

    /// Decodes a `sensor_msgs/msg/JointState`; `time` picks its stamp.
    pub fn push_joint_state(
        &mut self,
        data: &[u8],
        encoding: MessageEncoding,
        time: impl FnOnce(i128) -> i128,
    ) -> Result<(), emgpipe_io::msgs::CodecError> {
        let start = self.joint_positions.len();
        match encoding {
            MessageEncoding::Cdr => {
                let mut r = CdrReader::new(data)?;
                let stamp = read_header_stamp(&mut r)?;
                let layout = self.read_layout(&mut r)?;
                let len = r.f64s_into(&mut self.joint_positions)?;
                // Velocity and effort: not used, but a message that cannot hold them is
                // malformed, as the full decoder would say.
                r.skip_f64s()?;
                r.skip_f64s()?;
                self.joints.push(JointSample {
                    time_ns: time(stamp),
                    layout,
                    start,
                    len,
                });
            }
            MessageEncoding::Json => self.push_joint_json(data, time)?,
        }
        Ok(())
    }

    /// Appends `other` (the messages that follow this one's in the file), remapping its layouts.
    pub fn append(&mut self, other: Decoded) {
        let remap: Vec<usize> = other
            .layouts
            .into_iter()
            .map(
                |names| match self.layouts.iter().position(|l| *l == names) {
                    Some(i) => i,
                    None => {
                        self.layouts.push(names);
                        self.layouts.len() - 1
                    }
                },
            )
            .collect();
        let (volts, positions) = (self.emg_volts.len(), self.joint_positions.len());
        self.emg.extend(other.emg.into_iter().map(|b| EmgBlock {
            layout: remap[b.layout],
            start: b.start + volts,
            ..b
        }));
        self.emg_volts.extend_from_slice(&other.emg_volts);
        self.joints
            .extend(other.joints.into_iter().map(|j| JointSample {
                layout: remap[j.layout],
                start: j.start + positions,
                ..j
            }));
        self.joint_positions
            .extend_from_slice(&other.joint_positions);
        self.last_layout = other.last_layout.map(|l| remap[l]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emgpipe_io::msgs::{decode, encode, EmgBatch, Header, JointState, Time};

    fn batch(k: i32, names: &[&str]) -> EmgBatch {
        EmgBatch {
            header: Header {
                stamp: Time { sec: k, nanosec: 5 },
                frame_id: "emg".into(),
            },
            sample_rate_hz: 2000.0,
            channel_names: names.iter().map(|s| s.to_string()).collect(),
            volts_per_count: 1e-4,
            counts: (0..2 * names.len() as i16)
                .map(|c| c - 3 + k as i16)
                .collect(),
        }
    }

    fn state(k: i32, names: &[&str]) -> JointState {
        JointState {
            header: Header {
                stamp: Time { sec: k, nanosec: 0 },
                frame_id: String::new(),
            },
            name: names.iter().map(|s| s.to_string()).collect(),
            position: (0..names.len())
                .map(|i| i as f64 * 0.5 + k as f64)
                .collect(),
            velocity: vec![0.1; names.len()],
            effort: vec![],
        }
    }

    /// The compact CDR path, the JSON path (the full decoder) and chunk-wise decoding merged
    /// with `append` all give the same columns, with a layout change in the middle.
    #[test]
    fn cdr_json_and_merged_chunks_agree() {
        let emg_names = [&["a", "b"][..], &["a", "b"], &["b"], &["a", "b"]];
        let joint_names = [
            &["knee", "motor"][..],
            &["knee"],
            &["knee", "motor"],
            &["knee"],
        ];
        let decode_all = |encoding: MessageEncoding, range: std::ops::Range<usize>| {
            let mut d = Decoded::default();
            for k in range {
                let b = encode(&batch(k as i32, emg_names[k]), encoding).unwrap();
                d.push_emg_batch(&b, encoding, |t| t).unwrap();
                let j = encode(&state(k as i32, joint_names[k]), encoding).unwrap();
                d.push_joint_state(&j, encoding, |t| t + 1).unwrap();
            }
            d
        };
        let cdr = decode_all(MessageEncoding::Cdr, 0..4);
        let json = decode_all(MessageEncoding::Json, 0..4);
        let mut merged = decode_all(MessageEncoding::Cdr, 0..1);
        merged.append(decode_all(MessageEncoding::Cdr, 1..3));
        merged.append(decode_all(MessageEncoding::Cdr, 3..4));
        for d in [&json, &merged] {
            assert_eq!(d.layouts, cdr.layouts);
            assert_eq!(d.emg, cdr.emg);
            assert_eq!(d.joints, cdr.joints);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&d.emg_volts), bits(&cdr.emg_volts));
            assert_eq!(bits(&d.joint_positions), bits(&cdr.joint_positions));
        }
        // Layouts: [a, b], [knee, motor], [knee], [b]: each stored once.
        assert_eq!(cdr.layouts.len(), 4);
        assert_eq!(
            cdr.emg.iter().map(|b| b.layout).collect::<Vec<_>>(),
            [0, 0, 3, 0]
        );
        assert_eq!(cdr.emg[1].time_ns, 1_000_000_005);
        assert_eq!(cdr.joints[3].time_ns, 3_000_000_001);
        // Volts are counts × scale, sample-major.
        assert_eq!(cdr.emg_volts[..4], [-3.0 * 1e-4, -2.0 * 1e-4, -1e-4, 0.0]);
    }

    #[test]
    fn truncated_messages_are_errors_as_with_the_full_decoder() {
        let full = encode(&state(1, &["knee", "motor"]), MessageEncoding::Cdr).unwrap();
        for cut in [6, 20, full.len() - 9, full.len() - 1] {
            let mut d = Decoded::default();
            let compact = d.push_joint_state(&full[..cut], MessageEncoding::Cdr, |t| t);
            let reference = decode::<JointState>(&full[..cut], MessageEncoding::Cdr);
            assert!(compact.is_err() && reference.is_err(), "cut at {cut}");
        }
        let full = encode(&batch(1, &["a", "b"]), MessageEncoding::Cdr).unwrap();
        for cut in [3, 14, full.len() - 1] {
            let mut d = Decoded::default();
            assert!(d
                .push_emg_batch(&full[..cut], MessageEncoding::Cdr, |t| t)
                .is_err());
        }
    }
}
