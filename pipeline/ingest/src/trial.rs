//! Canonical raw trials (the typed core) and their tables (`raw_emg`, `raw_encoder`).

use arrow::record_batch::RecordBatch;
use emgpipe_io::{IoError, TableBuilder};

/// Raw EMG of one trial: every channel on one sample clock.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawEmg {
    pub channels: Vec<String>,
    pub muscles: Vec<Option<String>>,
    pub rate_hz: f64,
    /// Sample numbers from 0; dropped blocks leave jumps.
    pub sample_index: Vec<i64>,
    pub time_s: Vec<f64>,
    /// values_v[channel][sample].
    pub values_v: Vec<Vec<f64>>,
}

/// Encoder samples of one trial.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawEncoder {
    pub rate_hz: f64,
    pub sample_index: Vec<i64>,
    pub time_s: Vec<f64>,
    pub knee_angle_rad: Vec<Option<f64>>,
    pub motor_position_rad: Vec<Option<f64>>,
    pub spring_deflection_rad: Vec<Option<f64>>,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawTrial {
    pub subject_id: String,
    pub trial_id: String,
    pub emg: RawEmg,
    pub encoder: RawEncoder,
}

impl RawTrial {
    /// The long `raw_emg` table: channel-major, then by sample.
    pub fn emg_table(&self) -> Result<RecordBatch, IoError> {
        let samples = self.emg.time_s.len();
        let rows = samples * self.emg.channels.len();
        let mut channel = Vec::with_capacity(rows);
        let mut muscle = Vec::with_capacity(rows);
        let mut sample_index = Vec::with_capacity(rows);
        let mut time_s = Vec::with_capacity(rows);
        let mut value = Vec::with_capacity(rows);
        for (c, name) in self.emg.channels.iter().enumerate() {
            channel.extend(std::iter::repeat_n(name.as_str(), samples));
            muscle.extend(std::iter::repeat_n(self.emg.muscles[c].as_deref(), samples));
            sample_index.extend_from_slice(&self.emg.sample_index);
            time_s.extend_from_slice(&self.emg.time_s);
            value.extend_from_slice(&self.emg.values_v[c]);
        }
        TableBuilder::new("raw_emg")
            .utf8_repeat("subject_id", &self.subject_id, rows)
            .utf8_repeat("trial_id", &self.trial_id, rows)
            .utf8("channel", channel)
            .opt_utf8("muscle", muscle)
            .i64("sample_index", sample_index)
            .f64("time_s", time_s)
            .f64("value_v", value)
            .finish()
    }

    pub fn encoder_table(&self) -> Result<RecordBatch, IoError> {
        let n = self.encoder.time_s.len();
        TableBuilder::new("raw_encoder")
            .utf8_repeat("subject_id", &self.subject_id, n)
            .utf8_repeat("trial_id", &self.trial_id, n)
            .i64("sample_index", self.encoder.sample_index.clone())
            .f64("time_s", self.encoder.time_s.clone())
            .opt_f64("knee_angle_rad", self.encoder.knee_angle_rad.clone())
            .opt_f64(
                "motor_position_rad",
                self.encoder.motor_position_rad.clone(),
            )
            .opt_f64(
                "spring_deflection_rad",
                self.encoder.spring_deflection_rad.clone(),
            )
            .finish()
    }
}
