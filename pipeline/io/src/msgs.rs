//! The MCAP messages emgpipe writes and reads, in ROS 2 CDR and in JSON.
//!
//! Topics and types are documented in `schemas/README.md`. Each type has a CDR form (see
//! [`crate::cdr`]: little-endian, with the 4-byte encapsulation header ROS 2 uses) and a JSON
//! form through `serde_json` with the ROS field names.

use serde::{Deserialize, Serialize};

use crate::cdr::{CdrError, CdrMessage, CdrReader, CdrWriter};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `nanos` after the epoch.
    pub fn from_nanos(nanos: u64) -> Self {
        Self {
            sec: (nanos / 1_000_000_000) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch.
    pub fn to_nanos(self) -> i128 {
        self.sec as i128 * 1_000_000_000 + self.nanosec as i128
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the sample was taken.
    pub stamp: Time,
    /// The sensor's frame (unused by ingest).
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// The stamp of the positions.
    pub header: Header,
    /// The joints' names.
    pub name: Vec<String>,
    /// Positions [rad], in the order of `name`.
    pub position: Vec<f64>,
    /// Velocities [rad/s] (may be empty).
    pub velocity: Vec<f64>,
    /// Efforts [N·m] (may be empty).
    pub effort: Vec<f64>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// The dimension's label (e.g. `samples`, `channels`).
    pub label: String,
    /// Its length.
    pub size: u32,
    /// Its stride in elements.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// The dimensions, outermost first.
    pub dim: Vec<MultiArrayDimension>,
    /// Elements before the first.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// How `data` is laid out.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f64>,
}

/// `std_msgs/msg/Float32MultiArray` (read by ingest; same layout as the 64-bit one).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Float32MultiArray {
    /// How `data` is laid out.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f32>,
}

/// `emgpipe_msgs/msg/EmgBatch`: a block of consecutive samples of all EMG channels, as a
/// logger reads them from the ADC. `header.stamp` is the time of the first sample; sample `k`
/// of the block is at `stamp + k / sample_rate_hz`. `counts` is sample-major (all channels of
/// sample 0, then sample 1, ...), so `counts.len() = n_samples × channel_names.len()`.
/// Volts at the ADC input are `counts × volts_per_count`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EmgBatch {
    /// The stamp of the block's first sample.
    pub header: Header,
    /// Sampling rate [Hz].
    pub sample_rate_hz: f64,
    /// The channels, in the order of each sample's counts.
    pub channel_names: Vec<String>,
    /// Volts per ADC count.
    pub volts_per_count: f64,
    /// ADC counts, sample-major: `counts[k · channels + c]`.
    pub counts: Vec<i16>,
}

impl EmgBatch {
    /// Samples per channel in the block.
    pub fn samples(&self) -> usize {
        if self.channel_names.is_empty() {
            0
        } else {
            self.counts.len() / self.channel_names.len()
        }
    }
}

/// Message encodings of the MCAP registry that emgpipe speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MessageEncoding {
    /// `cdr` messages with `ros2msg` schemas.
    Cdr,
    /// `json` messages with `jsonschema` schemas.
    Json,
}

impl MessageEncoding {
    /// The MCAP channel's `message_encoding` (`cdr` or `json`).
    pub fn message_encoding(self) -> &'static str {
        match self {
            MessageEncoding::Cdr => "cdr",
            MessageEncoding::Json => "json",
        }
    }

    /// The MCAP schema's `encoding` (`ros2msg` or `jsonschema`).
    pub fn schema_encoding(self) -> &'static str {
        match self {
            MessageEncoding::Cdr => "ros2msg",
            MessageEncoding::Json => "jsonschema",
        }
    }

    /// The encoding a channel's `message_encoding` names, if known.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "cdr" => Some(MessageEncoding::Cdr),
            "json" => Some(MessageEncoding::Json),
            _ => None,
        }
    }
}

/// Failure to encode or decode one message.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The CDR bytes do not decode.
    #[error("{0}")]
    Cdr(#[from] CdrError),
    /// The JSON does not decode.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// A message in `encoding`.
pub fn encode<T: Serialize + CdrMessage>(
    message: &T,
    encoding: MessageEncoding,
) -> Result<Vec<u8>, CodecError> {
    Ok(match encoding {
        MessageEncoding::Cdr => {
            let mut w = CdrWriter::new();
            message.write_cdr(&mut w);
            w.finish()
        }
        MessageEncoding::Json => serde_json::to_vec(message)?,
    })
}

/// A message from its bytes in `encoding`.
pub fn decode<T: for<'de> Deserialize<'de> + CdrMessage>(
    bytes: &[u8],
    encoding: MessageEncoding,
) -> Result<T, CodecError> {
    Ok(match encoding {
        MessageEncoding::Cdr => T::read_cdr(&mut CdrReader::new(bytes)?)?,
        MessageEncoding::Json => serde_json::from_slice(bytes)?,
    })
}

/// A message whose CDR form is its fields in declaration order: one list gives the writer and
/// the reader, so the two cannot disagree. Each field names how it is coded: `value m` (a
/// primitive, written by value with the writer's method `m` and read with the reader's),
/// `by_ref m` (a string or sequence, written by reference) or `message T` (a nested message).
macro_rules! cdr_message {
    ($message:ident { $($field:ident: $kind:ident $codec:ident),+ $(,)? }) => {
        impl CdrMessage for $message {
            fn write_cdr(&self, w: &mut CdrWriter) {
                $(cdr_message!(@write w, self.$field, $kind $codec);)+
            }

            fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                Ok($message {
                    $($field: cdr_message!(@read r, $kind $codec),)+
                })
            }
        }
    };
    (@write $w:ident, $value:expr, value $method:ident) => { $w.$method($value) };
    (@write $w:ident, $value:expr, by_ref $method:ident) => { $w.$method(&$value) };
    (@write $w:ident, $value:expr, message $type:ident) => { $value.write_cdr($w) };
    (@read $r:ident, value $method:ident) => { $r.$method()? };
    (@read $r:ident, by_ref $method:ident) => { $r.$method()? };
    (@read $r:ident, message $type:ident) => { $type::read_cdr($r)? };
}

cdr_message!(Time { sec: value i32, nanosec: value u32 });
cdr_message!(Header { stamp: message Time, frame_id: by_ref string });

cdr_message!(JointState {
    header: message Header,
    name: by_ref strings,
    position: by_ref f64s,
    velocity: by_ref f64s,
    effort: by_ref f64s,
});

impl CdrMessage for MultiArrayLayout {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.u32(self.dim.len() as u32);
        for d in &self.dim {
            w.string(&d.label);
            w.u32(d.size);
            w.u32(d.stride);
        }
        w.u32(self.data_offset);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let n = r.u32()?;
        // A dimension is at least 13 bytes; cap the loop by what a sane layout can hold.
        if n > 64 {
            return Err(CdrError {
                offset: 4,
                message: format!("layout with {n} dimensions"),
            });
        }
        let dim = (0..n)
            .map(|_| {
                Ok(MultiArrayDimension {
                    label: r.string()?,
                    size: r.u32()?,
                    stride: r.u32()?,
                })
            })
            .collect::<Result<_, CdrError>>()?;
        Ok(MultiArrayLayout {
            dim,
            data_offset: r.u32()?,
        })
    }
}

cdr_message!(Float64MultiArray { layout: message MultiArrayLayout, data: by_ref f64s });
cdr_message!(Float32MultiArray { layout: message MultiArrayLayout, data: by_ref f32s });

cdr_message!(EmgBatch {
    header: message Header,
    sample_rate_hz: value f64,
    channel_names: by_ref strings,
    volts_per_count: value f64,
    counts: by_ref i16s,
});

/// A message type's schema: its registry name and its definition in each encoding.
pub struct MessageSchema {
    /// The registry name, e.g. `emgpipe_msgs/msg/EmgBatch`.
    pub name: &'static str,
    /// The `.msg` definition (for `ros2msg` schemas).
    pub ros2msg: &'static str,
    /// The JSON Schema (for `jsonschema` schemas).
    pub jsonschema: &'static str,
}

impl MessageSchema {
    /// The schema data an MCAP file of `encoding` carries.
    pub fn data(&self, encoding: MessageEncoding) -> &'static str {
        match encoding {
            MessageEncoding::Cdr => self.ros2msg,
            MessageEncoding::Json => self.jsonschema,
        }
    }

    /// Registers this schema in `writer`, in `encoding`, and a channel on `topic` that carries
    /// it in the same encoding; returns the channel's id (for `write_to_known_channel`). One
    /// call per topic, as `ros2 bag record` lays a file out.
    pub fn add_channel<W: std::io::Write + std::io::Seek>(
        &self,
        writer: &mut mcap::Writer<W>,
        encoding: MessageEncoding,
        topic: &str,
    ) -> Result<u16, mcap::McapError> {
        let schema_id = writer.add_schema(
            self.name,
            encoding.schema_encoding(),
            self.data(encoding).as_bytes(),
        )?;
        writer.add_channel(
            schema_id,
            topic,
            encoding.message_encoding(),
            &std::collections::BTreeMap::new(),
        )
    }
}

/// The line that separates dependent definitions in a `ros2msg` schema (as `ros2 bag` writes them).
pub const SEPARATOR: &str =
    "================================================================================";

// `concat!` needs literals, so the separator is spelled out here as well.
macro_rules! ros2msg {
    ($main:expr $(, $dep_name:literal => $dep:expr)*) => {
        concat!($main $(, "================================================================================", "\nMSG: ", $dep_name, "\n", $dep)*)
    };
}

/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: MessageSchema = MessageSchema {
    name: "sensor_msgs/msg/JointState",
    ros2msg: ros2msg!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        "std_msgs/Header" => "builtin_interfaces/Time stamp\nstring frame_id\n",
        "builtin_interfaces/Time" => "int32 sec\nuint32 nanosec\n"
    ),
    jsonschema: r#"{"type":"object","title":"sensor_msgs/msg/JointState","properties":{"header":{"type":"object","properties":{"stamp":{"type":"object","properties":{"sec":{"type":"integer"},"nanosec":{"type":"integer"}}},"frame_id":{"type":"string"}}},"name":{"type":"array","items":{"type":"string"}},"position":{"type":"array","items":{"type":"number"}},"velocity":{"type":"array","items":{"type":"number"}},"effort":{"type":"array","items":{"type":"number"}}}}"#,
};

/// `std_msgs/msg/Float64MultiArray`.
pub const FLOAT64_MULTI_ARRAY: MessageSchema = MessageSchema {
    name: "std_msgs/msg/Float64MultiArray",
    ros2msg: ros2msg!(
        "MultiArrayLayout layout\nfloat64[] data\n",
        "std_msgs/MultiArrayLayout" => "MultiArrayDimension[] dim\nuint32 data_offset\n",
        "std_msgs/MultiArrayDimension" => "string label\nuint32 size\nuint32 stride\n"
    ),
    jsonschema: r#"{"type":"object","title":"std_msgs/msg/Float64MultiArray","properties":{"layout":{"type":"object","properties":{"dim":{"type":"array","items":{"type":"object","properties":{"label":{"type":"string"},"size":{"type":"integer"},"stride":{"type":"integer"}}}},"data_offset":{"type":"integer"}}},"data":{"type":"array","items":{"type":"number"}}}}"#,
};

/// `emgpipe_msgs/msg/EmgBatch`.
pub const EMG_BATCH: MessageSchema = MessageSchema {
    name: "emgpipe_msgs/msg/EmgBatch",
    ros2msg: ros2msg!(
        "# Consecutive samples of all EMG channels; sample k is at header.stamp + k / sample_rate_hz.\n# counts is sample-major: counts[k * len(channel_names) + c]. Volts = counts * volts_per_count.\nstd_msgs/Header header\nfloat64 sample_rate_hz\nstring[] channel_names\nfloat64 volts_per_count\nint16[] counts\n",
        "std_msgs/Header" => "builtin_interfaces/Time stamp\nstring frame_id\n",
        "builtin_interfaces/Time" => "int32 sec\nuint32 nanosec\n"
    ),
    jsonschema: r#"{"type":"object","title":"emgpipe_msgs/msg/EmgBatch","properties":{"header":{"type":"object","properties":{"stamp":{"type":"object","properties":{"sec":{"type":"integer"},"nanosec":{"type":"integer"}}},"frame_id":{"type":"string"}}},"sample_rate_hz":{"type":"number"},"channel_names":{"type":"array","items":{"type":"string"}},"volts_per_count":{"type":"number"},"counts":{"type":"array","items":{"type":"integer","minimum":-32768,"maximum":32767}}}}"#,
};

#[cfg(test)]
mod tests {
    use super::*;

    fn joint_state() -> JointState {
        JointState {
            header: Header {
                stamp: Time {
                    sec: 3,
                    nanosec: 500,
                },
                frame_id: "exo".into(),
            },
            name: vec!["knee".into(), "motor".into()],
            position: vec![0.25, -1.5],
            velocity: vec![],
            effort: vec![],
        }
    }

    #[test]
    fn both_encodings_round_trip() {
        for enc in [MessageEncoding::Cdr, MessageEncoding::Json] {
            let m = joint_state();
            assert_eq!(
                decode::<JointState>(&encode(&m, enc).unwrap(), enc).unwrap(),
                m
            );
            let e = EmgBatch {
                header: Header::default(),
                sample_rate_hz: 2000.0,
                channel_names: vec!["a".into(), "b".into()],
                volts_per_count: 1e-4,
                counts: vec![1, -2, 32767, -32768],
            };
            assert_eq!(
                decode::<EmgBatch>(&encode(&e, enc).unwrap(), enc).unwrap(),
                e
            );
        }
    }

    #[test]
    fn cdr_layout_matches_ros2() {
        // Encapsulation header CDR_LE, then sec, nanosec, frame_id "exo\0" with its u32 length.
        let bytes = encode(&joint_state(), MessageEncoding::Cdr).unwrap();
        assert_eq!(&bytes[..4], &[0x00, 0x01, 0x00, 0x00]);
        assert_eq!(&bytes[4..8], &3i32.to_le_bytes());
        assert_eq!(&bytes[8..12], &500u32.to_le_bytes());
        assert_eq!(&bytes[12..16], &4u32.to_le_bytes());
        assert_eq!(&bytes[16..20], b"exo\0");
    }

    #[test]
    fn a_corrupt_length_prefix_is_an_error_not_a_crash() {
        let mut bytes = encode(&joint_state(), MessageEncoding::Cdr).unwrap();
        bytes[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<JointState>(&bytes, MessageEncoding::Cdr).is_err());
    }

    #[test]
    fn ros2msg_definitions_use_the_standard_separator() {
        assert!(JOINT_STATE
            .ros2msg
            .contains(&format!("{SEPARATOR}\nMSG: std_msgs/Header\n")));
    }
}
