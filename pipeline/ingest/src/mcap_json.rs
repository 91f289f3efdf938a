//! The JSON forms of `EmgBatch` and `JointState` decoded straight into [`Decoded`]'s flat
//! buffers, as the CDR path does: no struct per message, no `String` per channel or joint name.
//!
//! `serde_json` drives hand-written visitors (serde's derive would build the owned
//! `emgpipe_io::msgs` structs first): the names are compared with the last layout while they
//! are read and copied only when they differ, the counts and positions go straight into the
//! flat buffers, and the header's frame id and the velocities and efforts are checked for their
//! type and dropped. What is accepted and rejected is what the derived decoder accepts and
//! rejects for a JSON object: every field required, unknown fields ignored, a duplicated field
//! an error, `sec` an `i32`, `nanosec` a `u32`, counts `i16`, nothing after the object. (The
//! derive also reads a struct written as an array of its field values, which no logger writes;
//! that form is an error here.) Floats parse through
//! `serde_json`'s `float_roundtrip` parser, so each double is the one that was written.
//!
//! Faster JSON parsers were measured against this one and not adopted (docs/benchmarks.md,
//! "JSON messages").

use std::fmt;

use serde::de::{self, DeserializeSeed, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;

use crate::mcap_decode::{Decoded, EmgBlock, JointSample};
use emgpipe_io::msgs::{CodecError, Time};

/// A message's names against the layout it is compared with.
pub(crate) enum Names {
    /// The same names, in order, as the known layout.
    Same,
    /// Different names (or none known): these.
    New(Vec<String>),
}

/// A sequence of strings compared element by element with `known`.
struct NamesSeed<'a> {
    known: Option<&'a [String]>,
}

impl<'de> DeserializeSeed<'de> for NamesSeed<'_> {
    type Value = Names;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Names, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for NamesSeed<'_> {
    type Value = Names;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a sequence of strings")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Names, A::Error> {
        let known = self.known.unwrap_or(&[]);
        let mut differing: Option<Vec<String>> = None;
        let mut n = 0;
        loop {
            let expected = match differing {
                None => known.get(n).map(String::as_str),
                Some(_) => None,
            };
            match seq.next_element_seed(NameSeed { expected })? {
                None => break,
                Some(None) => {}
                Some(Some(name)) => differing
                    .get_or_insert_with(|| known[..n].to_vec())
                    .push(name),
            }
            n += 1;
        }
        Ok(match differing {
            None if self.known.is_some() && n == known.len() => Names::Same,
            None => Names::New(known[..n].to_vec()),
            Some(names) => Names::New(names),
        })
    }
}

/// One string: `None` when it equals `expected`, else the string.
struct NameSeed<'a> {
    expected: Option<&'a str>,
}

impl<'de> DeserializeSeed<'de> for NameSeed<'_> {
    type Value = Option<String>;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_str(self)
    }
}

impl Visitor<'_> for NameSeed<'_> {
    type Value = Option<String>;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a string")
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
        Ok((self.expected != Some(v)).then(|| v.to_owned()))
    }
}

/// A string read for its type and dropped (the header's frame id).
struct AnyStr;

impl<'de> Deserialize<'de> for AnyStr {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_str(AnyStr)
    }
}

impl Visitor<'_> for AnyStr {
    type Value = AnyStr;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a string")
    }
    fn visit_str<E: de::Error>(self, _: &str) -> Result<AnyStr, E> {
        Ok(AnyStr)
    }
}

/// `std_msgs/Header` as JSON: the stamp kept, the frame id checked.
#[derive(Deserialize)]
struct HeaderJson {
    stamp: Time,
    #[allow(dead_code)]
    frame_id: AnyStr,
}

/// Numbers of one type appended to a buffer (or only checked, with `None`); the count read.
struct AppendInto<'a, T> {
    buffer: Option<&'a mut Vec<f64>>,
    convert: fn(T) -> f64,
}

impl<'de, T: Deserialize<'de>> DeserializeSeed<'de> for AppendInto<'_, T> {
    type Value = usize;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<usize, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de, T: Deserialize<'de>> Visitor<'de> for AppendInto<'_, T> {
    type Value = usize;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a sequence of numbers")
    }
    fn visit_seq<A: SeqAccess<'de>>(mut self, mut seq: A) -> Result<usize, A::Error> {
        let mut n = 0;
        while let Some(v) = seq.next_element::<T>()? {
            if let Some(buffer) = self.buffer.as_deref_mut() {
                buffer.push((self.convert)(v));
            }
            n += 1;
        }
        Ok(n)
    }
}

fn f64_identity(v: f64) -> f64 {
    v
}

fn i16_to_f64(v: i16) -> f64 {
    f64::from(v)
}

#[derive(Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum EmgField {
    Header,
    SampleRateHz,
    ChannelNames,
    VoltsPerCount,
    Counts,
    #[serde(other)]
    Other,
}

#[derive(Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum JointField {
    Header,
    Name,
    Position,
    Velocity,
    Effort,
    #[serde(other)]
    Other,
}

/// Sets a field once: a second value is serde's "duplicate field" error.
fn once<T, E: de::Error>(slot: &mut Option<T>, value: T, name: &'static str) -> Result<(), E> {
    if slot.replace(value).is_some() {
        return Err(E::duplicate_field(name));
    }
    Ok(())
}

/// A field's value, or serde's "missing field" error.
fn required<T, E: de::Error>(slot: Option<T>, name: &'static str) -> Result<T, E> {
    slot.ok_or_else(|| E::missing_field(name))
}

/// What an EmgBatch leaves besides its counts (appended to `emg_volts` as raw counts).
struct EmgParts {
    stamp: Time,
    sample_rate_hz: f64,
    names: Names,
    volts_per_count: f64,
    counts: usize,
}

struct EmgVisitor<'a> {
    known: Option<&'a [String]>,
    volts: &'a mut Vec<f64>,
}

impl<'de> Visitor<'de> for EmgVisitor<'_> {
    type Value = EmgParts;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an emgpipe_msgs/msg/EmgBatch object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<EmgParts, A::Error> {
        let (mut header, mut rate, mut names, mut scale, mut counts) =
            (None, None, None, None, None);
        while let Some(key) = map.next_key::<EmgField>()? {
            match key {
                EmgField::Header => once(&mut header, map.next_value::<HeaderJson>()?, "header")?,
                EmgField::SampleRateHz => {
                    once(&mut rate, map.next_value::<f64>()?, "sample_rate_hz")?
                }
                EmgField::ChannelNames => once(
                    &mut names,
                    map.next_value_seed(NamesSeed { known: self.known })?,
                    "channel_names",
                )?,
                EmgField::VoltsPerCount => {
                    once(&mut scale, map.next_value::<f64>()?, "volts_per_count")?
                }
                EmgField::Counts => {
                    if counts.is_some() {
                        return Err(de::Error::duplicate_field("counts"));
                    }
                    counts = Some(map.next_value_seed(AppendInto::<i16> {
                        buffer: Some(&mut *self.volts),
                        convert: i16_to_f64,
                    })?);
                }
                EmgField::Other => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        Ok(EmgParts {
            stamp: required(header, "header")?.stamp,
            sample_rate_hz: required(rate, "sample_rate_hz")?,
            names: required(names, "channel_names")?,
            volts_per_count: required(scale, "volts_per_count")?,
            counts: required(counts, "counts")?,
        })
    }
}

struct JointParts {
    stamp: Time,
    names: Names,
    positions: usize,
}

struct JointVisitor<'a> {
    known: Option<&'a [String]>,
    positions: &'a mut Vec<f64>,
}

impl<'de> Visitor<'de> for JointVisitor<'_> {
    type Value = JointParts;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a sensor_msgs/msg/JointState object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<JointParts, A::Error> {
        let (mut header, mut names, mut positions, mut velocity, mut effort) =
            (None, None, None, None, None);
        let skip = || AppendInto::<f64> {
            buffer: None,
            convert: f64_identity,
        };
        while let Some(key) = map.next_key::<JointField>()? {
            match key {
                JointField::Header => once(&mut header, map.next_value::<HeaderJson>()?, "header")?,
                JointField::Name => once(
                    &mut names,
                    map.next_value_seed(NamesSeed { known: self.known })?,
                    "name",
                )?,
                JointField::Position => {
                    if positions.is_some() {
                        return Err(de::Error::duplicate_field("position"));
                    }
                    positions = Some(map.next_value_seed(AppendInto::<f64> {
                        buffer: Some(&mut *self.positions),
                        convert: f64_identity,
                    })?);
                }
                JointField::Velocity => {
                    once(&mut velocity, map.next_value_seed(skip())?, "velocity")?
                }
                JointField::Effort => once(&mut effort, map.next_value_seed(skip())?, "effort")?,
                JointField::Other => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        required(velocity, "velocity")?;
        required(effort, "effort")?;
        Ok(JointParts {
            stamp: required(header, "header")?.stamp,
            names: required(names, "name")?,
            positions: required(positions, "position")?,
        })
    }
}

/// Runs `visitor` over the whole of `data` (trailing characters are an error, as with
/// `serde_json::from_slice`).
fn parse<'de, V: Visitor<'de>>(data: &'de [u8], visitor: V) -> Result<V::Value, serde_json::Error> {
    let mut d = serde_json::Deserializer::from_slice(data);
    let value = d.deserialize_map(visitor)?;
    d.end()?;
    Ok(value)
}

/// `parsed`, or its error with `buffer` cut back to `start`: a rejected message leaves no trace.
fn kept_or_undone<T>(
    parsed: Result<T, serde_json::Error>,
    buffer: &mut Vec<f64>,
    start: usize,
) -> Result<T, CodecError> {
    parsed.map_err(|e| {
        buffer.truncate(start);
        e.into()
    })
}

impl Decoded {
    /// The layout index for names read against the last layout.
    fn layout_for(&mut self, names: Names) -> usize {
        match (names, self.last_layout()) {
            (Names::Same, Some(last)) => last,
            (Names::Same, None) => unreachable!("Same is only returned against a known layout"),
            (Names::New(names), _) => self.layout_of(names),
        }
    }

    /// Decodes a JSON `EmgBatch`; on an error the buffers are as they were.
    pub(crate) fn push_emg_json(
        &mut self,
        data: &[u8],
        time: impl FnOnce(i128) -> i128,
    ) -> Result<(), CodecError> {
        let start = self.emg_volts.len();
        let known = self.last_layout().map(|l| &self.layouts[l][..]);
        let parsed = parse(
            data,
            EmgVisitor {
                known,
                volts: &mut self.emg_volts,
            },
        );
        let parts = kept_or_undone(parsed, &mut self.emg_volts, start)?;
        // The counts went in as counts (the scale may come after them in the object); volts
        // are count × scale, the same product the CDR path and the derived decoder form.
        for v in &mut self.emg_volts[start..] {
            *v *= parts.volts_per_count;
        }
        let layout = self.layout_for(parts.names);
        self.emg.push(EmgBlock {
            time_ns: time(parts.stamp.to_nanos()),
            layout,
            sample_rate_hz: parts.sample_rate_hz,
            start,
            len: parts.counts,
        });
        Ok(())
    }

    /// Decodes a JSON `JointState`; on an error the buffers are as they were.
    pub(crate) fn push_joint_json(
        &mut self,
        data: &[u8],
        time: impl FnOnce(i128) -> i128,
    ) -> Result<(), CodecError> {
        let start = self.joint_positions.len();
        let known = self.last_layout().map(|l| &self.layouts[l][..]);
        let parsed = parse(
            data,
            JointVisitor {
                known,
                positions: &mut self.joint_positions,
            },
        );
        let parts = kept_or_undone(parsed, &mut self.joint_positions, start)?;
        let layout = self.layout_for(parts.names);
        self.joints.push(JointSample {
            time_ns: time(parts.stamp.to_nanos()),
            layout,
            start,
            len: parts.positions,
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emgpipe_io::msgs::{decode, EmgBatch, JointState, MessageEncoding};

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Keys in any order, unknown keys, escaped names, a layout that changes and changes back:
    /// the same values as the derived decoder, and each layout stored once.
    #[test]
    fn the_visitors_read_what_the_derived_decoder_reads() {
        let emg = [
            r#"{"header":{"stamp":{"sec":1,"nanosec":5},"frame_id":"emg"},"sample_rate_hz":2000.0,"channel_names":["rf","vm"],"volts_per_count":0.000152587890625,"counts":[-3,2,32767,-32768]}"#,
            r#"{"counts":[7,-8],"extra":{"a":[1,2]},"volts_per_count":1e-4,"channel_names":["rf","vm"],"header":{"frame_id":"","stamp":{"nanosec":0,"sec":2}},"sample_rate_hz":1000.5}"#,
            r#"{"header":{"stamp":{"sec":3,"nanosec":0},"frame_id":"e"},"sample_rate_hz":2000,"channel_names":["r\u0066","v\"m"],"volts_per_count":0.1,"counts":[1,2]}"#,
            r#"{"header":{"stamp":{"sec":4,"nanosec":0},"frame_id":"e"},"sample_rate_hz":2000,"channel_names":["rf"],"volts_per_count":0.1,"counts":[1]}"#,
            r#"{"header":{"stamp":{"sec":5,"nanosec":0},"frame_id":"e"},"sample_rate_hz":2000,"channel_names":["rf","vm","bf"],"volts_per_count":0.1,"counts":[1,2,3]}"#,
            r#" {"header":{"stamp":{"sec":6,"nanosec":0},"frame_id":"e"},"sample_rate_hz":2000,"channel_names":["rf","vm"],"volts_per_count":0.3,"counts":[]} "#,
        ];
        let joints = [
            r#"{"header":{"stamp":{"sec":1,"nanosec":0},"frame_id":""},"name":["knee","motor"],"position":[0.1,1.2345678901234567e-300],"velocity":[],"effort":[0.5,1]}"#,
            r#"{"position":[0.30000000000000004],"name":["knee"],"effort":[],"velocity":[2],"header":{"stamp":{"sec":-2,"nanosec":7},"frame_id":"x"}}"#,
            r#"{"header":{"stamp":{"sec":3,"nanosec":0},"frame_id":""},"name":["knee","motor"],"position":[-0.0,5e-324],"velocity":[],"effort":[],"covariance":null}"#,
        ];
        let mut fast = Decoded::default();
        let mut derived_volts = Vec::new();
        let mut derived_layouts: Vec<Vec<String>> = Vec::new();
        for m in emg {
            fast.push_emg_json(m.as_bytes(), |t| t).unwrap();
            let b: EmgBatch = decode(m.as_bytes(), MessageEncoding::Json).unwrap();
            derived_volts.extend(b.counts.iter().map(|c| *c as f64 * b.volts_per_count));
            let last = fast.emg.last().unwrap();
            assert_eq!(fast.layouts[last.layout], b.channel_names, "{m}");
            assert_eq!(last.time_ns, b.header.stamp.to_nanos());
            assert_eq!(last.sample_rate_hz.to_bits(), b.sample_rate_hz.to_bits());
            assert_eq!(last.len, b.counts.len());
            if !derived_layouts.contains(&b.channel_names) {
                derived_layouts.push(b.channel_names);
            }
        }
        assert_eq!(bits(&fast.emg_volts), bits(&derived_volts));
        let mut derived_positions = Vec::new();
        for m in joints {
            fast.push_joint_json(m.as_bytes(), |t| t + 1).unwrap();
            let s: JointState = decode(m.as_bytes(), MessageEncoding::Json).unwrap();
            derived_positions.extend_from_slice(&s.position);
            let last = fast.joints.last().unwrap();
            assert_eq!(fast.layouts[last.layout], s.name, "{m}");
            assert_eq!(last.time_ns, s.header.stamp.to_nanos() + 1);
            if !derived_layouts.contains(&s.name) {
                derived_layouts.push(s.name);
            }
        }
        assert_eq!(bits(&fast.joint_positions), bits(&derived_positions));
        assert_eq!(fast.layouts, derived_layouts);
    }

    /// Every message the derived decoder rejects is rejected, and leaves the buffers as they
    /// were.
    #[test]
    fn what_the_derived_decoder_rejects_is_rejected_without_a_trace() {
        let good = r#"{"header":{"stamp":{"sec":1,"nanosec":0},"frame_id":""},"sample_rate_hz":2000.0,"channel_names":["rf"],"volts_per_count":0.1,"counts":[1,2]}"#;
        let bad_emg = [
            good.replace(r#","counts":[1,2]"#, ""),
            good.replace(r#""counts":[1,2]"#, r#""counts":[1,2],"counts":[3]"#),
            good.replace("[1,2]", "[1,32768]"),
            good.replace("[1,2]", "[1,2.5]"),
            good.replace(r#""sec":1"#, r#""sec":2147483648"#),
            good.replace(r#""nanosec":0"#, r#""nanosec":-1"#),
            good.replace(r#""frame_id":"""#, r#""frame_id":3"#),
            good.replace(r#"["rf"]"#, r#"["rf",4]"#),
            good.replace(r#""sample_rate_hz":2000.0"#, r#""sample_rate_hz":"fast""#),
            format!("{good} x"),
            good[..good.len() - 9].to_string(),
            "[1,2]".to_string(),
        ];
        let mut d = Decoded::default();
        d.push_emg_json(good.as_bytes(), |t| t).unwrap();
        let before = d.clone();
        for m in &bad_emg {
            let derived = decode::<EmgBatch>(m.as_bytes(), MessageEncoding::Json);
            assert!(
                derived.is_err() || m.starts_with('['),
                "the derive accepts {m}"
            );
            assert!(
                d.push_emg_json(m.as_bytes(), |t| t).is_err(),
                "accepted {m}"
            );
            assert_eq!(d, before, "{m}");
        }
        let good = r#"{"header":{"stamp":{"sec":1,"nanosec":0},"frame_id":""},"name":["knee"],"position":[0.5],"velocity":[],"effort":[]}"#;
        let bad_joints = [
            good.replace(r#","effort":[]"#, ""),
            good.replace(r#""velocity":[]"#, r#""velocity":["x"]"#),
            good.replace(r#""position":[0.5]"#, r#""position":[0.5],"position":[1]"#),
            good.replace(r#""name":["knee"]"#, r#""name":"knee""#),
        ];
        d.push_joint_json(good.as_bytes(), |t| t).unwrap();
        let before = d.clone();
        for m in &bad_joints {
            assert!(
                decode::<JointState>(m.as_bytes(), MessageEncoding::Json).is_err(),
                "{m}"
            );
            assert!(
                d.push_joint_json(m.as_bytes(), |t| t).is_err(),
                "accepted {m}"
            );
            assert_eq!(d, before, "{m}");
        }
    }
}
