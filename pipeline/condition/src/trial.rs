//! One trial from raw samples to model inputs on the encoder clock: envelopes, knee
//! kinematics, and the measured human torque of paper 000 Eq. 12–13.

use emgpipe_filter::{butter, sosfiltfilt, Band, FilterError, SavitzkyGolay};
use emgpipe_ingest::{Clock, RawEnvelope, RawTrial};
use emgpipe_io::manifest::{EmgChannel, Sensors, Subject, Trial};
use emgpipe_model::{MeasuredGeometry, Muscle};

use crate::config::{ConditionConfig, Differentiation};
use crate::emg::{contiguous_runs, EmgChain};

const GRAVITY_M_PER_S2: f64 = 9.81;

/// A conditioned trial before normalization: envelopes are still in volts.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionedTrial {
    /// The manifest's subject id.
    pub subject_id: String,
    /// The manifest's trial id.
    pub trial_id: String,
    /// The trial's task.
    pub task: String,
    /// The grid: the encoder clock at the encoder rate, every sample from the first logged
    /// one (dropped samples are filled, so the sample numbers have no jumps).
    pub clock: Clock,
    /// The sample was filled by interpolation (an encoder or EMG gap).
    pub interpolated: Vec<bool>,
    /// The row is in the analysis window (kinematics and torque valid). Rows before it are
    /// envelope history ([`HISTORY_S`]): the delay and the activation dynamics run through
    /// them, and their kinematic columns are NaN.
    pub in_window: Vec<bool>,
    /// Knee angle [rad].
    pub knee_angle_rad: Vec<f64>,
    /// Knee angular velocity [rad/s].
    pub knee_velocity_rad_per_s: Vec<f64>,
    /// Knee angular acceleration [rad/s²].
    pub knee_acceleration_rad_per_s2: Vec<f64>,
    /// τ_e = K_s·θ_s; `None` without a spring encoder or K_s.
    pub exo_torque_nm: Option<Vec<f64>>,
    /// τ_g of Eq. 13; `None` without anthropometrics or posture.
    pub gravity_torque_nm: Option<Vec<f64>>,
    /// τ̂_h of Eq. 13 (or Eq. 12 when J and D are configured); `None` when either part is missing.
    pub human_torque_nm: Option<Vec<f64>>,
    /// Hip flexion and ankle angles [rad] on the grid (indexed by `SecondJoint::index`), where
    /// the source has them: the second joints of Eq. 6's multi-joint form.
    pub second_joint_rad: [Option<Vec<f64>>; 2],
    /// The second joints' angular velocities [rad/s], by the knee's differentiator.
    pub second_joint_velocity_rad_per_s: [Option<Vec<f64>>; 2],
    /// Musculotendon length, its rate dl_mt/dt (by the knee's differentiator) and knee moment
    /// arm of each known muscle (indexed by [`Muscle::index`]) where the dataset provides them
    /// per trial (OpenSim MuscleAnalysis); `None` elsewhere, where Eq. 6–7's polynomial gives
    /// them.
    pub measured_geometry: [Option<MeasuredGeometry>; MUSCLES],
    /// The envelope of each known muscle (indexed by [`Muscle::index`]), `None` for muscles
    /// without a channel.
    pub envelopes: [Option<MuscleEnvelope>; MUSCLES],
}

/// One muscle's envelope on the grid, with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct MuscleEnvelope {
    /// The envelope [V] (before normalization; dimensionless for a declared envelope).
    pub values_v: Vec<f64>,
    /// The channel it came from (for a muscle driven by another's channel, that channel).
    pub channel: String,
    /// For an envelope the dataset provided already normalized: what it is normalized to.
    pub declared_normalization: Option<String>,
}

/// How much envelope before the analysis window a conditioned trial keeps [s], where the
/// source has it: the delay (at most 0.3 s in the gait preset's search) and the activation dynamics
/// (time constants of tens of ms) then start from the measured past instead of from the
/// window's first sample.
pub const HISTORY_S: f64 = 1.0;

/// How many muscles a conditioned trial has slots for: every one the model knows.
pub const MUSCLES: usize = Muscle::KNOWN.len();

/// Linear fill of the encoder grid; refuses gaps longer than `max_gap` samples.
fn fill_grid(
    index: &[i64],
    values: &[Option<f64>],
    max_gap: i64,
    what: &str,
    rate_hz: f64,
) -> Result<(Vec<f64>, Vec<bool>), String> {
    let points: Vec<(i64, f64)> = index
        .iter()
        .zip(values)
        .filter_map(|(i, v)| v.filter(|x| x.is_finite()).map(|x| (*i, x)))
        .collect();
    let (first, last) = match (points.first(), points.last()) {
        (Some(f), Some(l)) => (f.0, l.0),
        _ => return Err(format!("no finite {what} samples")),
    };
    let mut out = Vec::with_capacity((last - first + 1) as usize);
    let mut filled = Vec::with_capacity(out.capacity());
    for pair in points.windows(2) {
        let ((i0, v0), (i1, v1)) = (pair[0], pair[1]);
        if i1 <= i0 {
            return Err(format!(
                "{what}: sample index {i1} after {i0} (not increasing)"
            ));
        }
        if i1 - i0 > max_gap + 1 {
            return Err(format!(
                "{what}: gap of {} samples ({:.3} s) after sample {i0} (t = {:.3} s) exceeds the {:.3} s interpolation limit",
                i1 - i0 - 1,
                (i1 - i0 - 1) as f64 / rate_hz,
                (i0 - first) as f64 / rate_hz,
                max_gap as f64 / rate_hz
            ));
        }
        for k in i0..i1 {
            let w = (k - i0) as f64 / (i1 - i0) as f64;
            out.push(v0 + w * (v1 - v0));
            filled.push(k != i0);
        }
    }
    out.push(points.last().unwrap().1);
    filled.push(false);
    Ok((out, filled))
}

/// Central differences (one-sided at the ends), as `numpy.gradient`.
fn gradient(x: &[f64], dt: f64) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|k| match k {
            0 => (x[1] - x[0]) / dt,
            k if k == n - 1 => (x[n - 1] - x[n - 2]) / dt,
            k => (x[k + 1] - x[k - 1]) / (2.0 * dt),
        })
        .collect()
}

/// Knee velocity and acceleration by the configured method.
pub fn knee_derivatives(
    knee: &[f64],
    rate: f64,
    config: &ConditionConfig,
) -> Result<(Vec<f64>, Vec<f64>), String> {
    derivatives(knee, "knee angle", rate, config)
}

/// The first and second time derivatives of any kinematic series (`what` names it in errors)
/// by the configured method, as for the knee: the second joints' angles and measured
/// musculotendon lengths go through the same differentiator, so that their velocities and the
/// knee's have the same delay and bandwidth.
pub fn derivatives(
    series: &[f64],
    what: &str,
    rate: f64,
    config: &ConditionConfig,
) -> Result<(Vec<f64>, Vec<f64>), String> {
    match config.kinematics_derivative {
        Differentiation::LowPassCentral => {
            let smoother = butter(2, Band::Lowpass(config.kinematics_cutoff_hz), rate)
                .map_err(|e| e.to_string())?;
            let smoothed =
                sosfiltfilt(&smoother, series, None).map_err(|e| format!("{what}: {e}"))?;
            let velocity = gradient(&smoothed, 1.0 / rate);
            let acceleration = gradient(&velocity, 1.0 / rate);
            Ok((velocity, acceleration))
        }
        Differentiation::SavitzkyGolay {
            window_s,
            polyorder,
        } => {
            if polyorder < 2 {
                return Err(format!(
                    "Savitzky–Golay polyorder {polyorder}: acceleration needs at least 2"
                ));
            }
            let window = ((window_s * rate / 2.0).round() as usize) * 2 + 1;
            let derivative = |d: usize| -> Result<Vec<f64>, String> {
                SavitzkyGolay::new(window, polyorder, d, 1.0 / rate)
                    .and_then(|f| f.apply(series))
                    .map_err(|e| format!("{what}: {e}"))
            };
            Ok((derivative(1)?, derivative(2)?))
        }
        Differentiation::HighGainObserver {
            gamma,
            epsilon,
            substeps,
        } => {
            let velocity = emgpipe_model::observer::HighGainObserver::default()
                .with_gamma(gamma)
                .and_then(|o| o.with_epsilon(epsilon))
                .and_then(|o| o.differentiate(series, rate, substeps))
                .map_err(|e| format!("{what}: {e}"))?;
            let acceleration = gradient(&velocity, 1.0 / rate);
            Ok((velocity, acceleration))
        }
    }
}

/// The encoder grid a trial is conditioned onto, and which of its samples were filled.
struct EncoderGrid<'a> {
    /// The encoders' sample indices as logged (with gaps).
    logged_index: &'a [i64],
    rate_hz: f64,
    /// Gaps up to this many samples are filled linearly.
    max_gap: i64,
    /// Samples on the full grid.
    len: usize,
    /// Per grid sample: filled by interpolation in some series.
    interpolated: Vec<bool>,
}

impl EncoderGrid<'_> {
    /// A series logged with the encoders, filled onto the grid ([`fill_grid`]); its filled
    /// samples are marked interpolated.
    fn fill(&mut self, values: &[Option<f64>], what: &str) -> Result<Vec<f64>, String> {
        let (filled, gaps) =
            fill_grid(self.logged_index, values, self.max_gap, what, self.rate_hz)?;
        if filled.len() != self.len {
            return Err(format!("{what} and knee angle cover different samples"));
        }
        self.interpolated
            .iter_mut()
            .zip(gaps)
            .for_each(|(a, b)| *a |= b);
        Ok(filled)
    }
}

/// The torques of paper 000 Eq. 12–13 and the measured one.
struct Torques {
    exo_torque_nm: Option<Vec<f64>>,
    gravity_torque_nm: Option<Vec<f64>>,
    human_torque_nm: Option<Vec<f64>>,
}

/// Eq. 13's τ_e = K_s·θ_s and τ_g, their sum τ̂_h (with Eq. 12's inertial and damping terms
/// when configured); an external knee moment (inverse dynamics, a torque sensor) is the measured
/// torque itself and takes precedence, since Eq. 12–13 estimate the same quantity from the
/// exoskeleton.
fn torques(
    raw: &RawTrial,
    trial: &Trial,
    subject: Option<&Subject>,
    sensors: &Sensors,
    config: &ConditionConfig,
    grid: &mut EncoderGrid,
    (knee, velocity, acceleration): (&[f64], &[f64], &[f64]),
) -> Result<Torques, String> {
    let enc = &raw.encoder;
    let exo_torque_nm = match (
        sensors.series_stiffness_nm_per_rad,
        enc.spring_deflection_rad.iter().any(|v| v.is_some()),
    ) {
        (Some(k_s), true) => {
            let spring = grid.fill(&enc.spring_deflection_rad, "spring deflection")?;
            Some(spring.iter().map(|s| k_s * s).collect::<Vec<_>>())
        }
        _ => None,
    };
    let gravity_moment = subject.and_then(|s| {
        match (
            s.shank_mass_kg,
            s.exo_lower_segment_mass_kg,
            s.com_distance_m,
        ) {
            (Some(m_sh), Some(m_seg), Some(l)) => Some((m_sh + m_seg) * GRAVITY_M_PER_S2 * l),
            _ => None,
        }
    });
    let gravity_torque_nm = match (gravity_moment, trial.shank_vertical_knee_angle_deg) {
        // Eq. 13 with the sine of the shank's angle from the vertical (0 standing, π/2 seated).
        (Some(m), Some(vertical_deg)) => Some(
            knee.iter()
                .map(|q| m * (q - vertical_deg.to_radians()).sin())
                .collect::<Vec<_>>(),
        ),
        _ => None,
    };
    let eq13_torque_nm = match (&exo_torque_nm, &gravity_torque_nm) {
        (Some(e), Some(g)) => Some(
            (0..knee.len())
                .map(|k| {
                    // Eq. 12's inertial and damping terms when configured, else Eq. 13.
                    let dynamic = config.inertia_kg_m2.unwrap_or(0.0) * acceleration[k]
                        + config.damping_nm_s_per_rad.unwrap_or(0.0) * velocity[k];
                    e[k] + g[k] + dynamic
                })
                .collect(),
        ),
        _ => None,
    };
    let human_torque_nm = if enc.knee_moment_nm.iter().any(|v| v.is_some()) {
        Some(grid.fill(&enc.knee_moment_nm, "knee moment")?)
    } else {
        eq13_torque_nm
    };
    Ok(Torques {
        exo_torque_nm,
        gravity_torque_nm,
        human_torque_nm,
    })
}

/// The second joints (hip, ankle) and the per-trial musculotendon geometry where the source
/// has them, with their rates by the knee's differentiator.
struct JointGeometry {
    second_joint_rad: [Option<Vec<f64>>; 2],
    second_joint_velocity_rad_per_s: [Option<Vec<f64>>; 2],
    measured_geometry: [Option<MeasuredGeometry>; MUSCLES],
}

fn joint_geometry(
    raw: &RawTrial,
    config: &ConditionConfig,
    grid: &mut EncoderGrid,
) -> Result<JointGeometry, String> {
    let enc = &raw.encoder;
    let rate = grid.rate_hz;
    let mut second_joint_rad: [Option<Vec<f64>>; 2] = Default::default();
    for (j, series) in enc.second_joint_rad.iter().enumerate() {
        if !series.is_empty() {
            let label = ["hip flexion angle", "ankle angle"][j];
            second_joint_rad[j] = Some(grid.fill(series, label)?);
        }
    }
    let mut second_joint_velocity_rad_per_s: [Option<Vec<f64>>; 2] = Default::default();
    for (j, angles) in second_joint_rad.iter().enumerate() {
        if let Some(angles) = angles {
            let label = ["hip flexion angle", "ankle angle"][j];
            second_joint_velocity_rad_per_s[j] = Some(derivatives(angles, label, rate, config)?.0);
        }
    }

    let mut measured_geometry: [Option<MeasuredGeometry>; MUSCLES] = Default::default();
    for unit in &enc.geometry {
        let muscle = Muscle::from_name(&unit.muscle).ok_or_else(|| {
            format!(
                "muscle_analysis unit {}: unknown muscle {:?} (known: {})",
                unit.unit,
                unit.muscle,
                Muscle::KNOWN.map(Muscle::name).join(", ")
            )
        })?;
        if measured_geometry[muscle.index()].is_some() {
            return Err(format!(
                "muscle_analysis: two units map to {} (one is {})",
                muscle.name(),
                unit.unit
            ));
        }
        let mut on_grid = |values: &[f64], label: &str| {
            let series: Vec<Option<f64>> = values.iter().map(|v| Some(*v)).collect();
            grid.fill(&series, &format!("{} {label}", unit.unit))
        };
        let mtu_length_m = on_grid(&unit.mtu_length_m, "length")?;
        let knee_moment_arm_m = on_grid(&unit.knee_moment_arm_m, "knee moment arm")?;
        let what = format!("{} musculotendon length", muscle.name());
        let mtu_velocity_m_per_s = derivatives(&mtu_length_m, &what, rate, config)?.0;
        measured_geometry[muscle.index()] = Some(MeasuredGeometry {
            mtu_length_m,
            mtu_velocity_m_per_s,
            knee_moment_arm_m,
        });
    }
    Ok(JointGeometry {
        second_joint_rad,
        second_joint_velocity_rad_per_s,
        measured_geometry,
    })
}

/// Each known muscle's envelope on the grid, by [`Muscle::index`].
type Envelopes = [Option<MuscleEnvelope>; MUSCLES];

/// Raw EMG through the chain of paper 000 §2.1 ([`EmgChain`]), each contiguous run's channels
/// together in SIMD lanes, resampled onto the encoder grid.
fn emg_envelopes(
    raw: &RawTrial,
    sensors: &Sensors,
    config: &ConditionConfig,
    grid: &Grid,
    interpolated: &mut [bool],
    out: &mut Envelopes,
) -> Result<(), String> {
    let chain = EmgChain::design(config, raw.emg.clock.rate_hz, sensors.mains_hz)
        .map_err(|e| e.to_string())?;
    let runs = contiguous_runs(&raw.emg.clock.sample_index);
    let mapped: Vec<(usize, &String, Muscle)> = raw
        .emg
        .channels
        .iter()
        .enumerate()
        .filter_map(|(c, name)| {
            let muscle = raw.emg.muscles[c].as_deref().and_then(Muscle::from_name)?;
            Some((c, name, muscle))
        })
        .collect();
    for &(c, name, _) in &mapped {
        for &(a, b) in &runs {
            if let Some(bad) = raw.emg.values_v[c][a..b]
                .iter()
                .position(|v| !v.is_finite())
            {
                return Err(format!(
                    "EMG channel {name}: non-finite value at t = {:.4} s",
                    raw.emg.clock.time_s[a + bad]
                ));
            }
        }
    }
    // One allocation per channel (`vec![v; m]` would clone `v` without its capacity).
    let mut times: Vec<Vec<f64>> = (0..mapped.len())
        .map(|_| Vec::with_capacity(raw.emg.clock.len()))
        .collect();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); mapped.len()];
    for &(a, b) in &runs {
        // The channels of one run share their clock: filtered together, in SIMD lanes.
        let segments: Vec<&[f64]> = mapped
            .iter()
            .map(|&(c, _, _)| &raw.emg.values_v[c][a..b])
            .collect();
        for (k, env) in chain.envelopes(&segments).into_iter().enumerate() {
            let env = match env {
                Ok(env) => env,
                // A fragment between two dropped blocks is too short to filter; it joins the
                // gap, which the interpolation limit then judges.
                Err(FilterError::TooShort { .. }) => continue,
                Err(e) => {
                    return Err(format!(
                        "EMG channel {}, segment at t = {:.3} s: {e}",
                        mapped[k].1, raw.emg.clock.time_s[a]
                    ))
                }
            };
            times[k].extend_from_slice(&raw.emg.clock.time_s[a..b]);
            if values[k].is_empty() {
                // The usual trial without gaps: one segment, taken over without a copy.
                values[k] = env;
            } else {
                values[k].extend(env);
            }
        }
    }
    for (k, &(_, name, muscle)) in mapped.iter().enumerate() {
        let sampled = grid.resample(
            name,
            &times[k],
            &values[k],
            raw.emg.clock.rate_hz,
            interpolated,
        )?;
        out[muscle.index()] = Some(MuscleEnvelope {
            values_v: sampled,
            channel: name.clone(),
            declared_normalization: None,
        });
    }
    Ok(())
}

/// Processed envelopes pass through: no filtering, their declared normalization kept; only
/// resampled onto the grid (never down: that would alias).
fn declared_envelopes(
    env: &RawEnvelope,
    config: &ConditionConfig,
    grid: &Grid,
    grid_rate_hz: f64,
    interpolated: &mut [bool],
    out: &mut Envelopes,
) -> Result<(), String> {
    for (c, name) in env.channels.iter().enumerate() {
        let Some(muscle) = env.muscles[c].as_deref().and_then(Muscle::from_name) else {
            continue;
        };
        if let Some(k) = env.values[c].iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "envelope channel {name}: non-finite value at t = {:.4} s",
                env.clock.time_s[k]
            ));
        }
        let mut times = Vec::with_capacity(env.clock.len());
        let mut values = Vec::with_capacity(env.clock.len());
        for (a, b) in contiguous_runs(&env.clock.sample_index) {
            times.extend_from_slice(&env.clock.time_s[a..b]);
            values.extend(env.values[c][a..b].iter().map(|v| {
                if config.clamp_envelope_at_zero {
                    v.max(0.0)
                } else {
                    *v
                }
            }));
        }
        // Onto a slower grid: a zero-phase low-pass at 0.4 × the grid's rate first (a 4th-order
        // Butterworth, 80 % of its Nyquist frequency), so nothing above the grid's Nyquist
        // frequency folds back. A processed envelope has no content there (it is low-passed at a
        // few Hz), so in its band the filter changes nothing; ringing or noise it does remove.
        let values = if env.clock.rate_hz > 2.0 * grid_rate_hz {
            let anti_alias = butter(4, Band::Lowpass(0.4 * grid_rate_hz), env.clock.rate_hz)
                .map_err(|e| format!("envelope channel {name}: {e}"))?;
            sosfiltfilt(&anti_alias, &values, None)
                .map_err(|e| format!("envelope channel {name}: {e}"))?
        } else {
            values
        };
        let sampled = grid.resample(name, &times, &values, env.clock.rate_hz, interpolated)?;
        out[muscle.index()] = Some(MuscleEnvelope {
            values_v: sampled,
            channel: name.clone(),
            declared_normalization: Some(env.normalization.clone()),
        });
    }
    Ok(())
}

/// A channel standing in for muscles without an electrode of their own (manifest
/// `also_drives`): its envelope is copied to each muscle that has none.
fn also_drives(channels: &[EmgChannel], out: &mut Envelopes) -> Result<(), String> {
    for channel in channels {
        let Some(source) = channel.muscle.as_deref().and_then(Muscle::from_name) else {
            continue;
        };
        for target in &channel.also_drives {
            let target = Muscle::from_name(target).ok_or_else(|| {
                format!(
                    "channel {}: also_drives names unknown muscle {target:?}",
                    channel.name
                )
            })?;
            if out[target.index()].is_none() {
                out[target.index()] = out[source.index()].clone();
            }
        }
    }
    Ok(())
}

/// Conditions one raw trial onto its encoder grid: knee kinematics, the torques
/// ([`torques`], Eq. 12–13), the joint geometry, the EMG envelopes (paper 000 §2.1) or the
/// dataset's processed ones, and `also_drives`. Errors name what is wrong and where.
pub fn condition_trial(
    raw: &RawTrial,
    trial: &Trial,
    subject: Option<&Subject>,
    sensors: &Sensors,
    channels: &[EmgChannel],
    config: &ConditionConfig,
) -> Result<ConditionedTrial, String> {
    let enc = &raw.encoder;
    let rate = enc.clock.rate_hz;
    if enc.clock.sample_index.is_empty() {
        return Err("no encoder samples".into());
    }
    let max_gap = (config.max_interpolated_gap_s * rate).floor() as i64;
    let (knee, interpolated) = fill_grid(
        &enc.clock.sample_index,
        &enc.knee_angle_rad,
        max_gap,
        "knee angle",
        rate,
    )?;
    config.validate_kinematics_for_rate(rate)?;
    let first_index = enc.clock.sample_index[0];
    let n = knee.len();
    let t0 = enc.clock.time_s[0];
    let mut encoder_grid = EncoderGrid {
        logged_index: &enc.clock.sample_index,
        rate_hz: rate,
        max_gap,
        len: n,
        interpolated,
    };

    let (velocity, acceleration) = knee_derivatives(&knee, rate, config)?;
    let torques = torques(
        raw,
        trial,
        subject,
        sensors,
        config,
        &mut encoder_grid,
        (&knee, &velocity, &acceleration),
    )?;
    let geometry = joint_geometry(raw, config, &mut encoder_grid)?;

    // History: whole grid periods of envelope before the window, up to HISTORY_S.
    let envelope_start = [
        raw.emg.clock.time_s.first(),
        raw.envelope.as_ref().and_then(|e| e.clock.time_s.first()),
    ]
    .into_iter()
    .flatten()
    .copied()
    .fold(f64::INFINITY, f64::min);
    let history = if envelope_start < t0 {
        (((t0 - envelope_start) * rate + 1e-9).floor() as usize)
            .min((HISTORY_S * rate).ceil() as usize)
    } else {
        0
    };
    let total = history + n;
    let sample_index: Vec<i64> = (0..total as i64)
        .map(|k| k - history as i64 + first_index)
        .collect();
    let time_s: Vec<f64> = (0..total)
        .map(|k| t0 + (k as f64 - history as f64) / rate)
        .collect();
    let mut in_window = vec![true; total];
    in_window[..history].fill(false);
    // The window's series behind `history` NaN rows.
    let pad = |v: Vec<f64>| {
        if history == 0 {
            return v;
        }
        let mut out = vec![f64::NAN; history];
        out.extend(v);
        out
    };
    let pad_opt = |v: Option<Vec<f64>>| v.map(pad);
    let mut interpolated = vec![false; history];
    interpolated.extend(encoder_grid.interpolated);
    let mut envelopes = Envelopes::default();
    let grid = Grid {
        time_s: &time_s,
        max_gap_s: config.max_interpolated_gap_s,
    };
    if !raw.emg.channels.is_empty() {
        emg_envelopes(
            raw,
            sensors,
            config,
            &grid,
            &mut interpolated,
            &mut envelopes,
        )?;
    }
    if let Some(env) = &raw.envelope {
        declared_envelopes(env, config, &grid, rate, &mut interpolated, &mut envelopes)?;
    }
    also_drives(channels, &mut envelopes)?;

    Ok(ConditionedTrial {
        subject_id: raw.subject_id.clone(),
        trial_id: raw.trial_id.clone(),
        task: trial.task.clone(),
        clock: Clock {
            rate_hz: rate,
            sample_index,
            time_s,
        },
        interpolated,
        in_window,
        knee_angle_rad: pad(knee),
        knee_velocity_rad_per_s: pad(velocity),
        knee_acceleration_rad_per_s2: pad(acceleration),
        exo_torque_nm: pad_opt(torques.exo_torque_nm),
        gravity_torque_nm: pad_opt(torques.gravity_torque_nm),
        human_torque_nm: pad_opt(torques.human_torque_nm),
        second_joint_rad: geometry.second_joint_rad.map(pad_opt),
        second_joint_velocity_rad_per_s: geometry.second_joint_velocity_rad_per_s.map(pad_opt),
        measured_geometry: geometry.measured_geometry.map(|g| {
            g.map(|g| MeasuredGeometry {
                mtu_length_m: pad(g.mtu_length_m),
                mtu_velocity_m_per_s: pad(g.mtu_velocity_m_per_s),
                knee_moment_arm_m: pad(g.knee_moment_arm_m),
            })
        }),
        envelopes,
    })
}

/// The encoder clock that envelopes are resampled onto.
struct Grid<'a> {
    time_s: &'a [f64],
    max_gap_s: f64,
}

impl Grid<'_> {
    /// Linear interpolation of one envelope (`times`, `values`, gaps already cut out) onto the
    /// grid; a gap longer than the limit, or an envelope that starts or ends too far from the
    /// encoders, is an error naming the channel and time. The envelope is band-limited far below
    /// either rate (e.g. 6 Hz), so interpolation onto the encoder clock needs no anti-aliasing of
    /// its own; an envelope more than twice as fast as the grid is refused by the caller.
    fn resample(
        &self,
        name: &str,
        times: &[f64],
        values: &[f64],
        source_rate_hz: f64,
        interpolated: &mut [bool],
    ) -> Result<Vec<f64>, String> {
        if times.is_empty() {
            return Err(format!("channel {name}: no segment long enough to filter"));
        }
        let max_gap_s = self.max_gap_s;
        let period = 1.0 / source_rate_hz;
        let mut sampled = Vec::with_capacity(self.time_s.len());
        let mut j = 0;
        for (k, &t) in self.time_s.iter().enumerate() {
            while j + 1 < times.len() && times[j + 1] <= t {
                j += 1;
            }
            let (v, filled) = if t <= times[0] {
                if times[0] - t > max_gap_s {
                    return Err(format!(
                        "channel {name} starts {:.3} s after the encoders",
                        times[0] - t
                    ));
                }
                (values[0], times[0] - t > period)
            } else if j + 1 >= times.len() {
                if t - times[j] > max_gap_s {
                    return Err(format!(
                        "channel {name} ends {:.3} s before the encoders",
                        t - times[j]
                    ));
                }
                (values[j], t - times[j] > period)
            } else {
                let span = times[j + 1] - times[j];
                if span > max_gap_s {
                    return Err(format!(
                        "channel {name}: gap of {span:.3} s at t = {:.3} s exceeds the {max_gap_s:.3} s interpolation limit",
                        times[j]
                    ));
                }
                let w = (t - times[j]) / span;
                (
                    values[j] + w * (values[j + 1] - values[j]),
                    span > 1.5 * period,
                )
            };
            sampled.push(v);
            interpolated[k] |= filled;
        }
        Ok(sampled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_gaps_are_filled_and_long_ones_named() {
        let index = [0, 1, 2, 5, 6];
        let values = [Some(0.0), Some(1.0), Some(2.0), Some(5.0), Some(6.0)];
        let (filled, flags) = fill_grid(&index, &values, 2, "knee angle", 1000.0).unwrap();
        assert_eq!(filled, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(flags, vec![false, false, false, true, true, false, false]);
        let err = fill_grid(&index, &values, 1, "knee angle", 1000.0).unwrap_err();
        assert!(
            err.contains("gap of 2 samples") && err.contains("after sample 2"),
            "{err}"
        );
    }

    /// A 1 Hz, 0.6 rad swing over 3 s at 1 kHz, quantized like a 2^17-count encoder:
    /// (rate, ω, angles).
    fn quantized_knee_swing() -> (f64, f64, Vec<f64>) {
        let rate = 1000.0;
        let w = 2.0 * std::f64::consts::PI;
        let step = 2.0 * std::f64::consts::PI / 131072.0;
        let knee = (0..3000)
            .map(|k| ((0.6 * (w * k as f64 / rate).sin()) / step).round() * step)
            .collect();
        (rate, w, knee)
    }

    /// The knee's velocity and acceleration by `method`, the rest of the configuration default.
    fn derivatives_by(
        method: Differentiation,
        knee: &[f64],
        rate: f64,
    ) -> Result<(Vec<f64>, Vec<f64>), String> {
        let config = ConditionConfig {
            kinematics_derivative: method,
            ..ConditionConfig::default()
        };
        knee_derivatives(knee, rate, &config)
    }

    #[test]
    fn both_derivative_methods_track_a_knee_swing() {
        let (rate, w, knee) = quantized_knee_swing();
        for method in [
            Differentiation::LowPassCentral,
            Differentiation::SavitzkyGolay {
                window_s: 0.051,
                polyorder: 3,
            },
        ] {
            let (v, a) = derivatives_by(method, &knee, rate).unwrap();
            // Away from the ends (the low-pass start-up transient), against the exact derivatives.
            let (mut ev, mut ea) = (0.0f64, 0.0f64);
            for k in 200..2800 {
                let t = k as f64 / rate;
                ev = ev.max((v[k] - 0.6 * w * (w * t).cos()).abs());
                ea = ea.max((a[k] + 0.6 * w * w * (w * t).sin()).abs());
            }
            assert!(ev < 0.01 * 0.6 * w, "{method:?}: velocity error {ev}");
            assert!(
                ea < 0.05 * 0.6 * w * w,
                "{method:?}: acceleration error {ea}"
            );
        }
        let bad = Differentiation::SavitzkyGolay {
            window_s: 0.051,
            polyorder: 1,
        };
        assert!(derivatives_by(bad, &knee, rate)
            .unwrap_err()
            .contains("at least 2"));
    }

    #[test]
    fn the_high_gain_observer_tracks_a_knee_swing_with_its_lag() {
        // The swing of the test above through Eq. 47 at the paper's gains: against the
        // observer's own steady-state response b·s/(s² + a·s + b) (and ×s for acceleration),
        // not the exact derivative, which it lags by ~5 ms (3 % of the velocity amplitude).
        let (rate, w, knee) = quantized_knee_swing();
        let paper = Differentiation::HighGainObserver {
            gamma: 10.0,
            epsilon: 0.005,
            substeps: 1,
        };
        let (v, a) = derivatives_by(paper, &knee, rate).unwrap();
        let observer = emgpipe_model::observer::HighGainObserver::default();
        let (mut ev, mut ea, mut lag) = (0.0f64, 0.0f64, 0.0f64);
        for k in 500..2999 {
            let t = k as f64 / rate;
            let (velocity, acceleration) = observer.steady_state_for_sine(w, t);
            ev = ev.max((v[k] - 0.6 * velocity).abs());
            ea = ea.max((a[k] - 0.6 * acceleration).abs());
            lag = lag.max((v[k] - 0.6 * w * (w * t).cos()).abs());
        }
        println!("observer: velocity {ev:.2e}, acceleration {ea:.2e}, lag {lag:.2e}");
        assert!(ev < 0.002 * 0.6 * w, "velocity error {ev}");
        // Encoder quantization (4.8e-5 rad) reaches x̂₂ with gain ≈ 110 near Nyquist, and the
        // central difference of x̂₂ can amplify a velocity error by at most 1/dt (plus its own
        // O((ω·dt)²) error): measured 3.6 rad/s², 15 % of the amplitude, so the observer's
        // acceleration is noise-dominated with a 17-bit encoder.
        assert!(
            ea <= ev * rate + 1e-3 * 0.6 * w * w,
            "acceleration error {ea} beyond what the velocity error {ev} allows"
        );
        assert!(lag > 0.02 * 0.6 * w, "the observer should lag: {lag}");
        let bad = Differentiation::HighGainObserver {
            gamma: 10.0,
            epsilon: -1.0,
            substeps: 1,
        };
        assert!(derivatives_by(bad, &knee, rate).unwrap_err().contains("ε"));
    }

    #[test]
    fn gradient_of_a_parabola_is_exact_inside() {
        let x: Vec<f64> = (0..10).map(|k| (k as f64 * 0.1).powi(2)).collect();
        let g = gradient(&x, 0.1);
        for (k, v) in g.iter().enumerate().take(9).skip(1) {
            assert!((v - 2.0 * k as f64 * 0.1).abs() < 1e-12);
        }
    }
}
