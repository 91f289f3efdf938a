//! Canonical raw trials (the typed core) and their tables (`raw_emg`, `raw_encoder`).

use arrow_array::RecordBatch;
use emgpipe_io::schema::RepeatedItem;
use emgpipe_io::{series_columns, IoError, TableBuilder};

/// The clock of one stream of a trial (EMG, encoders, envelopes): each has its own rate and
/// its own dropped samples, and conditioning puts them on one grid.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clock {
    /// The rate the manifest declares [Hz] (ingest checks the measured rate against it).
    pub rate_hz: f64,
    /// Each sample's number on that rate's grid, from 0 at the stream's first sample; dropped
    /// samples leave jumps.
    pub sample_index: Vec<i64>,
    /// Sample times from the stream's first sample [s].
    pub time_s: Vec<f64>,
}

impl Clock {
    /// A clock at `rate_hz` with no samples yet.
    pub fn at(rate_hz: f64) -> Self {
        Clock {
            rate_hz,
            sample_index: Vec::new(),
            time_s: Vec::new(),
        }
    }

    /// The rate a clock's sample numbers and times imply, `(i_last − i_first) / (t_last −
    /// t_first)`: how a clock whose rate no manifest declares is read back from its table, the
    /// same number ingest computed from the same stored samples. `None` below two samples.
    pub fn rate_of(sample_index: &[i64], time_s: &[f64]) -> Option<f64> {
        let (n, m) = (sample_index.len(), time_s.len());
        if n < 2 || n != m || time_s[m - 1] <= time_s[0] {
            return None;
        }
        Some((sample_index[n - 1] - sample_index[0]) as f64 / (time_s[m - 1] - time_s[0]))
    }

    /// Samples on the clock.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// Whether the stream has no samples.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }
}

/// Raw EMG of one trial: every channel on one sample clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawEmg {
    /// Channel names, as the manifest gives them.
    pub channels: Vec<String>,
    /// The muscle each channel records (`None`: not mapped).
    pub muscles: Vec<Option<String>>,
    /// The EMG's clock (the amplifier's rate).
    pub clock: Clock,
    /// values_v[channel][sample].
    pub values_v: Vec<Vec<f64>>,
}

/// Encoder samples of one trial.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawEncoder {
    /// The encoders' clock (or the kinematics file's).
    pub clock: Clock,
    /// Knee angle [rad], flexion positive; `None` where a sample lacks it.
    pub knee_angle_rad: Vec<Option<f64>>,
    /// Motor position on the link side [rad].
    pub motor_position_rad: Vec<Option<f64>>,
    /// Series-spring deflection [rad].
    pub spring_deflection_rad: Vec<Option<f64>>,
    /// An external knee moment (inverse dynamics, a torque sensor), flexion positive.
    pub knee_moment_nm: Vec<Option<f64>>,
    /// Hip flexion and ankle angles [rad] where the source has them (empty otherwise), indexed
    /// by `emgpipe_model::SecondJoint::index`.
    pub second_joint_rad: [Vec<Option<f64>>; 2],
    /// Per-unit musculotendon geometry on this clock (OpenSim MuscleAnalysis), where the
    /// source has it.
    pub geometry: Vec<RawGeometry>,
}

/// One unit's musculotendon length and knee moment arm as logged, sample by sample on the
/// encoder clock (`schemas/raw_geometry.json`); conditioning puts it on the grid and adds its
/// rate (`emgpipe_model::MeasuredGeometry`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawGeometry {
    /// The unit's column in the source files, e.g. `rect_fem_r`.
    pub unit: String,
    /// The model muscle the manifest maps it to.
    pub muscle: String,
    /// Musculotendon length [m], per sample.
    pub mtu_length_m: Vec<f64>,
    /// r = ∂l_mt/∂θ with θ knee flexion (this project's sign).
    pub knee_moment_arm_m: Vec<f64>,
}

impl RawEncoder {
    /// Second joint `j`'s angles as a column of `n` rows (all null when the source has none).
    pub fn second_joint(&self, j: usize, n: usize) -> Vec<Option<f64>> {
        if self.second_joint_rad[j].is_empty() {
            vec![None; n]
        } else {
            self.second_joint_rad[j].clone()
        }
    }
}

/// Envelopes a dataset provides already processed, on their own clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawEnvelope {
    /// Channel names, as the dataset gives them.
    pub channels: Vec<String>,
    /// The muscle each channel stands for (`None`: not mapped).
    pub muscles: Vec<Option<String>>,
    /// What the source declares the envelopes normalized to.
    pub normalization: String,
    /// The envelopes' own clock.
    pub clock: Clock,
    /// values[channel][sample], dimensionless.
    pub values: Vec<Vec<f64>>,
}

/// What validation found in a trial that did not stop it (for the ingest report).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Findings {
    /// Problems that did not stop the trial, each naming where.
    pub warnings: Vec<String>,
    /// The EMG rate measured from the timestamps [Hz].
    pub emg_rate_hz: Option<f64>,
    /// The kinematics rate measured from the timestamps [Hz].
    pub kinematics_rate_hz: Option<f64>,
    /// Runs of missing samples.
    pub gaps: usize,
    /// Their total duration [s].
    pub gap_duration_s: f64,
    /// The longest clock's span.
    pub duration_s: Option<f64>,
}

impl Findings {
    pub(crate) fn add_clock(&mut self, report: &crate::checks::ClockReport, what: &str) {
        self.gaps += report.gaps;
        self.gap_duration_s += report.gap_duration_s;
        self.duration_s = Some(self.duration_s.unwrap_or(0.0).max(report.duration_s));
        self.warnings.extend(report.describe_gaps(what));
    }
}

/// One trial as ingest read it, before any processing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawTrial {
    /// The manifest's subject id.
    pub subject_id: String,
    /// The manifest's trial id.
    pub trial_id: String,
    /// The raw EMG (empty for datasets of processed envelopes).
    pub emg: RawEmg,
    /// The encoders (or the OpenSim kinematics and dynamics).
    pub encoder: RawEncoder,
    /// Present when the source holds processed envelopes instead of (or besides) raw EMG.
    pub envelope: Option<RawEnvelope>,
    /// What the checks found.
    pub findings: Findings,
}

impl RawTrial {
    /// The raw EMG and encoders of the manifest's `trial` (no processed envelopes).
    pub fn of_emg(
        trial: &emgpipe_io::manifest::Trial,
        emg: RawEmg,
        encoder: RawEncoder,
        findings: Findings,
    ) -> Self {
        RawTrial {
            subject_id: trial.subject.clone(),
            trial_id: trial.id.clone(),
            emg,
            encoder,
            envelope: None,
            findings,
        }
    }

    /// The `raw_emg` table: one row per sample, one value column per channel (its channel and
    /// muscle in the column's metadata).
    pub fn emg_table(&self) -> Result<RecordBatch, IoError> {
        let e = &self.emg;
        let items: Vec<RepeatedItem> = e
            .channels
            .iter()
            .zip(&e.muscles)
            .map(|(channel, muscle)| RepeatedItem {
                item: channel.clone(),
                metadata: muscle
                    .iter()
                    .map(|m| ("emgpipe.muscle".to_string(), m.clone()))
                    .collect(),
            })
            .collect();
        let n = e.clock.len();
        let b = TableBuilder::with_items("raw_emg", &items)
            .utf8_repeat("subject_id", &self.subject_id, n)
            .utf8_repeat("trial_id", &self.trial_id, n);
        let mut table = series_columns!(b, e.clock; i64: sample_index; f64: time_s);
        let column = emg_value_field();
        for (channel, values) in e.channels.iter().zip(&e.values_v) {
            table = table.f64(&column.instance_name(channel), values.clone());
        }
        table.finish()
    }

    /// Subject, trial, channel, muscle, sample index, time and value columns of a long
    /// (channel-major) table.
    fn long_table(
        &self,
        builder: TableBuilder,
        channels: &[String],
        muscles: &[Option<String>],
        clock: &Clock,
        values: &[Vec<f64>],
        value_column: &str,
    ) -> TableBuilder {
        let samples = clock.len();
        let rows = samples * channels.len();
        let mut channel = Vec::with_capacity(rows);
        let mut muscle = Vec::with_capacity(rows);
        let mut index = Vec::with_capacity(rows);
        let mut time = Vec::with_capacity(rows);
        let mut value = Vec::with_capacity(rows);
        for (c, name) in channels.iter().enumerate() {
            channel.extend(std::iter::repeat_n(name.as_str(), samples));
            muscle.extend(std::iter::repeat_n(muscles[c].as_deref(), samples));
            index.extend_from_slice(&clock.sample_index);
            time.extend_from_slice(&clock.time_s);
            value.extend_from_slice(&values[c]);
        }
        builder
            .utf8_repeat("subject_id", &self.subject_id, rows)
            .utf8_repeat("trial_id", &self.trial_id, rows)
            .utf8("channel", channel)
            .opt_utf8("muscle", muscle)
            .i64("sample_index", index)
            .f64("time_s", time)
            .f64(value_column, value)
    }

    /// The `raw_encoder` table (`schemas/raw_encoder.json`).
    pub fn encoder_table(&self) -> Result<RecordBatch, IoError> {
        let n = self.encoder.clock.len();
        let b = TableBuilder::new("raw_encoder")
            .utf8_repeat("subject_id", &self.subject_id, n)
            .utf8_repeat("trial_id", &self.trial_id, n);
        let b = series_columns!(b, self.encoder.clock; i64: sample_index; f64: time_s);
        series_columns!(b, self.encoder;
            opt_f64: knee_angle_rad, motor_position_rad, spring_deflection_rad, knee_moment_nm)
        .opt_f64("hip_flexion_rad", self.encoder.second_joint(0, n))
        .opt_f64("ankle_angle_rad", self.encoder.second_joint(1, n))
        .finish()
    }

    /// The long `raw_geometry` table, unit-major; `None` when the trial has no measured
    /// geometry.
    pub fn geometry_table(&self) -> Option<Result<RecordBatch, IoError>> {
        let g = &self.encoder.geometry;
        if g.is_empty() {
            return None;
        }
        let units: Vec<String> = g.iter().map(|u| u.unit.clone()).collect();
        let muscles: Vec<Option<String>> = g.iter().map(|u| Some(u.muscle.clone())).collect();
        let lengths: Vec<Vec<f64>> = g.iter().map(|u| u.mtu_length_m.clone()).collect();
        let arms: Vec<f64> = g
            .iter()
            .flat_map(|u| u.knee_moment_arm_m.iter().copied())
            .collect();
        Some(
            self.long_table(
                TableBuilder::new("raw_geometry"),
                &units,
                &muscles,
                &self.encoder.clock,
                &lengths,
                "mtu_length_m",
            )
            .f64("knee_moment_arm_m", arms)
            .finish(),
        )
    }

    /// The long `raw_envelope` table, channel-major; `None` when the trial has no envelopes.
    pub fn envelope_table(&self) -> Option<Result<RecordBatch, IoError>> {
        let env = self.envelope.as_ref()?;
        let rows = env.clock.len() * env.channels.len();
        Some(
            self.long_table(
                TableBuilder::new("raw_envelope"),
                &env.channels,
                &env.muscles,
                &env.clock,
                &env.values,
                "value",
            )
            .utf8_repeat("normalization", &env.normalization, rows)
            .finish(),
        )
    }
}

fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> Result<&'a T, String> {
    batch
        .column_by_name(name)
        .ok_or_else(|| format!("missing column {name}"))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| format!("column {name} has the wrong type"))
}

/// The per-channel value field of `raw_emg` (its schema file's repeated field).
fn emg_value_field() -> &'static emgpipe_io::schema::FieldSpec {
    emgpipe_io::table_schema("raw_emg")
        .fields
        .iter()
        .find(|f| f.repeated_per.is_some())
        .expect("schemas/raw_emg.json has a per-channel field")
}

impl RawTrial {
    /// Rebuilds a trial from its `raw_emg`, `raw_envelope`, `raw_geometry` and `raw_encoder`
    /// tables (as [`Self::emg_table`] and the other writers write them: channel-major).
    pub fn from_tables(
        emg: Option<&RecordBatch>,
        envelope: Option<&RecordBatch>,
        geometry: Option<&RecordBatch>,
        encoder: &RecordBatch,
        emg_rate_hz: Option<f64>,
        encoder_rate_hz: Option<f64>,
    ) -> Result<Self, String> {
        use arrow_array::{Array, Float64Array, StringArray};
        let subject = column::<StringArray>(encoder, "subject_id")?;
        let trial = column::<StringArray>(encoder, "trial_id")?;
        if subject.is_empty() {
            return Err("empty raw_encoder table".into());
        }
        let mut raw = RawTrial {
            subject_id: subject.value(0).to_string(),
            trial_id: trial.value(0).to_string(),
            ..RawTrial::default()
        };
        let opt = |name: &str| -> Result<Vec<Option<f64>>, String> {
            Ok(column::<Float64Array>(encoder, name)?.iter().collect())
        };
        raw.encoder = RawEncoder {
            clock: wide_clock(encoder, encoder_rate_hz)?,
            knee_angle_rad: opt("knee_angle_rad")?,
            motor_position_rad: opt("motor_position_rad")?,
            spring_deflection_rad: opt("spring_deflection_rad")?,
            knee_moment_nm: opt("knee_moment_nm")?,
            second_joint_rad: [opt("hip_flexion_rad")?, opt("ankle_angle_rad")?].map(|v| {
                if v.iter().all(Option::is_none) {
                    Vec::new()
                } else {
                    v
                }
            }),
            geometry: Vec::new(),
        };
        raw.emg.clock.rate_hz = emg_rate_hz.unwrap_or(f64::NAN);
        if let Some(emg) = emg {
            let value = emg_value_field();
            raw.emg.clock = wide_clock(emg, emg_rate_hz)?;
            let schema = emg.schema();
            for field in schema.fields().iter().skip(4) {
                let channel = field
                    .metadata()
                    .get("emgpipe.channel")
                    .map(String::as_str)
                    .or_else(|| value.item_of(field.name()))
                    .ok_or_else(|| format!("raw_emg column {} is no channel", field.name()))?
                    .to_string();
                raw.emg
                    .muscles
                    .push(field.metadata().get("emgpipe.muscle").cloned());
                raw.emg
                    .values_v
                    .push(column::<Float64Array>(emg, field.name())?.values().to_vec());
                raw.emg.channels.push(channel);
            }
        }
        if let Some(envelope) = envelope {
            let long = LongChannels::read(envelope, "value", emg_rate_hz)?;
            let normalization = column::<StringArray>(envelope, "normalization")?;
            raw.envelope = Some(RawEnvelope {
                channels: long.channels,
                muscles: long.muscles,
                normalization: if normalization.is_empty() {
                    String::new()
                } else {
                    normalization.value(0).to_string()
                },
                clock: long.clock,
                values: long.values,
            });
        }
        if let Some(geometry) = geometry {
            let rate = Some(raw.encoder.clock.rate_hz);
            let lengths = LongChannels::read(geometry, "mtu_length_m", rate)?;
            let arms = LongChannels::read(geometry, "knee_moment_arm_m", rate)?;
            if lengths.clock.sample_index != raw.encoder.clock.sample_index {
                return Err("raw_geometry is not on the raw_encoder clock".into());
            }
            raw.encoder.geometry = lengths
                .channels
                .into_iter()
                .zip(lengths.muscles)
                .zip(lengths.values.into_iter().zip(arms.values))
                .map(
                    |((unit, muscle), (mtu_length_m, knee_moment_arm_m))| RawGeometry {
                        unit,
                        muscle: muscle.unwrap_or_default(),
                        mtu_length_m,
                        knee_moment_arm_m,
                    },
                )
                .collect();
        }
        Ok(raw)
    }
}

/// The clock columns of a wide (one row per sample) table, at the manifest's `rate_hz`.
/// A table's clock at the declared rate, or (none declared: OpenSim files carry their own) at
/// the rate its samples imply ([`Clock::rate_of`]).
fn wide_clock(batch: &RecordBatch, rate_hz: Option<f64>) -> Result<Clock, String> {
    use arrow_array::{Float64Array, Int64Array};
    let sample_index = column::<Int64Array>(batch, "sample_index")?
        .values()
        .to_vec();
    let time_s = column::<Float64Array>(batch, "time_s")?.values().to_vec();
    Ok(Clock {
        rate_hz: rate_hz
            .or_else(|| Clock::rate_of(&sample_index, &time_s))
            .unwrap_or(f64::NAN),
        sample_index,
        time_s,
    })
}

/// Channels of a long (channel-major) table, split back into one series each.
struct LongChannels {
    channels: Vec<String>,
    muscles: Vec<Option<String>>,
    clock: Clock,
    values: Vec<Vec<f64>>,
}

impl LongChannels {
    /// Reads `value_column` per channel; the clock is the first channel's, at `rate_hz` (or
    /// the rate its samples imply).
    fn read(batch: &RecordBatch, value_column: &str, rate_hz: Option<f64>) -> Result<Self, String> {
        use arrow_array::{Array, Float64Array, Int64Array, StringArray};
        let channel = column::<StringArray>(batch, "channel")?;
        let muscle = column::<StringArray>(batch, "muscle")?;
        let index = column::<Int64Array>(batch, "sample_index")?.values();
        let time = column::<Float64Array>(batch, "time_s")?.values();
        let value = column::<Float64Array>(batch, value_column)?.values();
        let mut out = LongChannels {
            channels: Vec::new(),
            muscles: Vec::new(),
            clock: Clock::at(f64::NAN),
            values: Vec::new(),
        };
        let mut start = 0;
        while start < channel.len() {
            let name = channel.value(start);
            let mut end = start;
            while end < channel.len() && channel.value(end) == name {
                end += 1;
            }
            if out.channels.is_empty() {
                out.clock.sample_index = index[start..end].to_vec();
                out.clock.time_s = time[start..end].to_vec();
            } else if end - start != out.clock.len() {
                return Err(format!(
                    "channel {name} has {} samples, the first channel {}",
                    end - start,
                    out.clock.len()
                ));
            }
            out.channels.push(name.to_string());
            out.muscles
                .push((!muscle.is_null(start)).then(|| muscle.value(start).to_string()));
            out.values.push(value[start..end].to_vec());
            start = end;
        }
        out.clock.rate_hz = rate_hz
            .or_else(|| Clock::rate_of(&out.clock.sample_index, &out.clock.time_s))
            .unwrap_or(f64::NAN);
        Ok(out)
    }
}
