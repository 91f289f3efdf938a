//! What a calibration run does, with its defaults and why.

use std::collections::BTreeMap;

use emgpipe_model::{ModelOptions, Muscle, PARAMETER_NAMES, PARAMETER_SYMBOLS};
use serde::{Deserialize, Serialize};

/// Which trials a subject is calibrated on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "trials")]
pub enum CalibrationSplit {
    /// Trials whose manifest `role` is `calibration`. The synthetic cohorts and the Table 1
    /// protocol mark the even-numbered trials so (paper 000 §3.1 calibrates on half of them).
    ManifestRole,
    /// Even-numbered trials, whatever the manifest says.
    EvenNumbered,
    /// Exactly these trial ids.
    Trials(Vec<String>),
}

/// Stopping rules of [`crate::solver::TrustRegionReflective`] for this problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// The solver stops after this many iterations.
    pub max_iterations: u64,
    /// … or when a step lowers the cost by less than this share of it (scipy's `ftol`).
    pub cost_tolerance: f64,
    /// … or when the step is this small relative to x (scipy's `xtol`).
    pub step_tolerance: f64,
    /// … or when the scaled gradient's largest entry is below this (scipy's `gtol`).
    pub gradient_tolerance: f64,
    /// Scale the variables by the Jacobian's column norms (scipy's `x_scale='jac'`).
    pub jacobian_scaling: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        // scipy's least_squares defaults, so that the benchmark compares like with like.
        Self {
            max_iterations: 200,
            cost_tolerance: 1e-8,
            step_tolerance: 1e-8,
            gradient_tolerance: 1e-8,
            jacobian_scaling: true,
        }
    }
}

/// How the maximum isometric forces are calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StrengthTying {
    /// Each unit's Fmax is its own parameter (paper 000 §3.1).
    #[default]
    PerMuscle,
    /// One strength factor per muscle group (quadriceps, hamstrings, gastrocnemii) multiplies
    /// the nominal Fmax of its units, as CEINMS calibrates "strength coefficients" per group
    /// (Lloyd & Besier 2003; Pizzolato et al. 2015): the units' relative strengths stay the
    /// anatomical ones, which surface EMG of one channel per group cannot separate.
    PerGroup,
}

/// Activation dynamics between the envelope and Eq. 1's nonlinearity (none in paper 000).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum ActivationDynamics {
    /// u(t) = e(t − d): the paper's model.
    #[default]
    None,
    /// The critically damped second-order recursive filter of Lloyd & Besier 2003 (Eq. 2–3;
    /// Buchanan et al. 2004): `u(t) = α·e(t−d) − β1·u(t−1) − β2·u(t−2)` with β1 = c1 + c2,
    /// β2 = c1·c2, α = 1 + β1 + β2 (unit gain), at `rate_hz`. On another clock the filter keeps
    /// its poles in continuous time (each pole −cₖ raised to rate_hz / clock rate), so the same
    /// c1, c2 mean the same dynamics at 100 Hz and at 1 kHz. c1, c2 ∈ (−1, 0]: real poles (CEINMS
    /// subject files carry them per muscle; −0.5 each in the CEINMS-RT gait2392 file).
    SecondOrder {
        /// c1, the first pole's coefficient.
        c1: f64,
        /// c2, the second pole's coefficient.
        c2: f64,
        /// The rate c1 and c2 are given at [Hz].
        rate_hz: f64,
    },
    /// A first-order low-pass `τ·du/dt = e − u` (exact discretization on the trial's clock).
    FirstOrder {
        /// τ [s].
        time_constant_s: f64,
    },
}

/// The electromechanical delay d: the envelopes drive the model at t − d. Fitted per subject by
/// an outer search around the least-squares fit: every delay of the grid `min_s..=max_s` in
/// steps of `step_s` is calibrated (warm-started from its neighbour) and the one with the lowest
/// mean squared residual wins; the envelope is linearly interpolated between its samples, so the
/// grid need not fall on the clock. A best delay on the grid's upper edge is not a minimum:
/// the search then goes on in the same steps while the cost keeps falling, up to `limit_s`.
/// The default grid is the single delay 0 (paper 000).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DelaySearch {
    /// Smallest delay of the grid [s].
    pub min_s: f64,
    /// Largest delay of the grid [s].
    pub max_s: f64,
    /// Grid step [s].
    pub step_s: f64,
    /// How far past `max_s` the search may follow a falling cost (≥ max_s; = max_s: never).
    pub limit_s: f64,
}

impl Default for DelaySearch {
    fn default() -> Self {
        Self {
            min_s: 0.0,
            max_s: 0.0,
            step_s: 0.01,
            limit_s: 0.0,
        }
    }
}

impl DelaySearch {
    /// The grid's delays in seconds.
    pub fn grid(&self) -> Vec<f64> {
        let steps = ((self.max_s - self.min_s) / self.step_s + 1e-9).floor() as usize;
        (0..=steps)
            .map(|k| self.min_s + k as f64 * self.step_s)
            .collect()
    }
}

/// A Gaussian prior on every free parameter centred on its nominal value: the fit becomes a
/// maximum a posteriori estimate, `½Σw·r² + ½·λ·Σw·Σⱼ((x̃ⱼ − 1)/sⱼ)²`, where x̃ⱼ is the
/// parameter over its nominal value, sⱼ a quarter of its normalized box width (the box's edges
/// two standard deviations out for a box centred on nominal) and λ = `weight`. With the data
/// term a sum over samples, λ is per unit of sample weight: moving one parameter by one prior
/// standard deviation costs as much as raising the mean squared torque residual by λ (N·m)².
/// Parameters the data cannot determine then stay near nominal instead of on a bound.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorConfig {
    /// λ in (N·m)²; 0 for no prior (plain least squares, paper 000).
    pub weight: f64,
}

/// Settings chosen by cross-validation inside the calibration trials, never on held-out ones.
/// The calibration samples are cut into `folds` contiguous blocks of equal duration (of the
/// concatenated calibration trials); each candidate is calibrated on all blocks but one and
/// scored by its NRMSE (Eq. 14) on the one left out, and `rule` picks the winner from the
/// mean scores. The winner is then calibrated on all calibration samples. Empty lists: nothing
/// is selected and the configured `prior` and `activation_dynamics` are used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SettingsSelection {
    /// Contiguous blocks each calibration trial is cut into; each is held out once.
    pub folds: usize,
    /// Candidate prior weights λ.
    pub prior_weights: Vec<f64>,
    /// Candidate activation dynamics.
    pub activation_dynamics: Vec<ActivationDynamics>,
    /// Candidate half-widths of C0's box as a share of the tendon slack length (see
    /// `c0_slack_fraction`); empty: `c0_slack_fraction` as configured.
    #[serde(default)]
    pub c0_slack_fractions: Vec<f64>,
    /// How a candidate is picked from the folds' scores.
    pub rule: SelectionRule,
}

impl Default for SettingsSelection {
    fn default() -> Self {
        Self {
            folds: 4,
            prior_weights: Vec::new(),
            activation_dynamics: Vec::new(),
            c0_slack_fractions: Vec::new(),
            rule: SelectionRule::LowestMean,
        }
    }
}

/// How cross-validation picks a candidate from its mean held-out NRMSEs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectionRule {
    /// The lowest mean; ties keep the earlier candidate.
    LowestMean,
    /// The one-standard-error rule (Hastie, Tibshirani & Friedman, *The Elements of Statistical
    /// Learning*, 2nd ed., 2009, §7.10): among the candidates whose mean is within one standard
    /// error of the best mean (the standard deviation of the best candidate's fold scores over
    /// √folds), the one with the largest prior weight, then the narrowest C0 box, then the
    /// lowest mean among equals. Four folds
    /// of one walk cannot tell candidates apart more finely than that, and of those it cannot
    /// tell apart this keeps the most regularized: fewer parameters driven onto their bounds by
    /// what the folds could not resolve.
    OneStandardError,
}

impl SettingsSelection {
    /// Whether there is more than one candidate to choose from.
    pub fn is_active(&self) -> bool {
        self.prior_weights.len() > 1
            || self.activation_dynamics.len() > 1
            || self.c0_slack_fractions.len() > 1
    }
}

/// The named presets: starting points that a configuration file's keys override.
pub const PRESETS: [&str; 2] = ["karavas2015", "gait"];

/// The tasks of paper 000's Table 1 protocol (isometric and slow flexion–extension against the
/// exoskeleton, and the MVC trials): the `karavas2015` preset is made for them.
pub const TABLE1_TASKS: [&str; 4] = ["flexion", "extension", "mvc_extension", "mvc_flexion"];

/// The preset that fits a subject's calibration trials, by their tasks: `karavas2015` when
/// every one is a Table 1 task ([`TABLE1_TASKS`]), else `gait` (walking and every other dynamic
/// task, where the delay, the activation dynamics and a cross-validated prior matter). No
/// trials: `karavas2015`.
pub fn preset_for_tasks<'a>(tasks: impl IntoIterator<Item = &'a str>) -> &'static str {
    if tasks.into_iter().all(|t| TABLE1_TASKS.contains(&t)) {
        "karavas2015"
    } else {
        "gait"
    }
}

/// The calibration of paper 000 §3.1 and its knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrateConfig {
    /// Which preset the other fields started from (reported; `karavas2015` or `gait`).
    pub preset: String,
    /// Which of the subject's trials are calibration trials.
    pub split: CalibrationSplit,
    /// Half-width of each parameter's box as a fraction of |nominal| (paper 000 §3.1: ±10 %).
    pub bound_fraction: f64,
    /// Explicit boxes `[lower, upper]` in physical units for single parameters, keyed
    /// `<muscle>.<parameter or symbol>`, e.g. `"biceps_femoris.Fmax"`; they replace the
    /// ±`bound_fraction` box (and must contain the nominal value).
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Boxes relative to nominal, `[lower factor, upper factor]`, for a parameter of every
    /// muscle or one muscle's (same keys as `bounds`), e.g. `"Fmax" = [0.5, 2.5]`.
    pub relative_bounds: BTreeMap<String, [f64; 2]>,
    /// If set, C0's box is ± this share of the unit's tendon slack length: with a rigid tendon
    /// C0 and l_s^t enter only as C0 − l_s^t, so this is the tendon slack length's box that
    /// CEINMS calibrates (Pizzolato et al. 2015: ±5 %).
    pub c0_slack_fraction: Option<f64>,
    /// Which units share one strength factor on Fmax.
    pub strength: StrengthTying,
    /// The Gaussian prior on the normalized parameters.
    pub prior: PriorConfig,
    /// The electromechanical delay grid.
    pub delay: DelaySearch,
    /// The excitation-to-activation filter before Eq. 1.
    pub activation_dynamics: ActivationDynamics,
    /// The settings chosen by cross-validation inside the calibration trials.
    pub selection: SettingsSelection,
    /// Parameters held at nominal: a symbol or name for all muscles (`"A"`), or one muscle's
    /// (`"rectus_femoris.C0"`). A parameter whose nominal is 0 has an empty ±10 % box and is
    /// always fixed (e.g. the gait2392 biceps femoris pennation).
    ///
    /// Default: `["lo_m"]`. With the rigid tendon the model has an exact scaling symmetry
    /// (see `fit::scaling_symmetry`): lo_m, C0 − l_s, C1, C2 × λ with Fmax / λ give the same
    /// torque, so torque data cannot separate lo_m from the other four. Left free (`fixed = []`,
    /// the paper's seven), the solver wanders along that flat valley into the bounds and stops
    /// on its iteration limit (measured on the sample cohort: 200 iterations, no convergence);
    /// fixed, it converges on the cost tolerance. Holding lo_m at its anatomical value is the
    /// usual practice (it comes from dissection or imaging, not from joint torques).
    pub fixed: Vec<String>,
    /// Weight of each trial's residuals, by trial id (default 1).
    pub trial_weights: BTreeMap<String, f64>,
    /// Rate the residuals are taken at: every k-th sample with k = round(trial rate / this),
    /// at least 1. The envelopes are low-passed at 6 Hz and the kinematics at 10 Hz, so 100 Hz
    /// (k = 10 on a 1 kHz encoder clock, k = 1 on the 100 Hz CEINMS-RT files) keeps every feature
    /// the model can respond to, and neighbouring residuals are less correlated, which keeps the
    /// Gauss–Newton standard errors less optimistic (see [`crate::identifiability`]).
    pub residual_rate_hz: f64,
    /// Number of starts: the nominal values, then seeded uniform draws inside the box. The
    /// lowest final cost wins.
    pub starts: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// The solver's stopping rules.
    pub solver: SolverSettings,
    /// The model the parameters are fitted for. Only the rigid tendon can be differentiated
    /// exactly (see `emgpipe_model::rigid_tendon_flexion_torque`).
    pub model: ModelOptions,
    /// A parameter is reported as poorly identified when its standard error exceeds this share
    /// of its box half-width, or when it correlates beyond `max_correlation` with another.
    pub max_relative_standard_error: f64,
    /// See `max_relative_standard_error`.
    pub max_correlation: f64,
}

impl Default for CalibrateConfig {
    /// The `karavas2015` preset: paper 000 §3.1, ±10 % boxes, no delay, no dynamics, no prior.
    fn default() -> Self {
        Self {
            preset: "karavas2015".into(),
            split: CalibrationSplit::ManifestRole,
            bound_fraction: 0.10,
            bounds: BTreeMap::new(),
            relative_bounds: BTreeMap::new(),
            c0_slack_fraction: None,
            strength: StrengthTying::PerMuscle,
            prior: PriorConfig::default(),
            delay: DelaySearch::default(),
            activation_dynamics: ActivationDynamics::None,
            selection: SettingsSelection::default(),
            fixed: vec!["lo_m".into()],
            trial_weights: BTreeMap::new(),
            residual_rate_hz: 100.0,
            starts: 3,
            seed: 2015,
            solver: SolverSettings::default(),
            model: ModelOptions::default(),
            max_relative_standard_error: 0.5,
            max_correlation: 0.95,
        }
    }
}

impl CalibrateConfig {
    /// A named preset (see [`PRESETS`]).
    ///
    /// `gait`, for over-ground or treadmill walking with processed envelopes of unknown
    /// normalization, follows what CEINMS calibrates (Lloyd & Besier 2003; Pizzolato et al.
    /// 2015; the CEINMS-RT `Calibration.xml` of the gait data: strength coefficients, shape
    /// factor and tendon slack length, electromechanical delay 0.1 s):
    /// - strength: one factor per muscle group, in [0.5, 2.5] × nominal Fmax (CEINMS's range
    ///   for strength coefficients);
    /// - A in (−3, 0), the whole range of paper 000 Eq. 1;
    /// - C0 within ±5, ±10 or ±15 % of the tendon slack length, chosen by cross-validation
    ///   (below). ±5 % is CEINMS's usual tendon slack length range; wider boxes let the rigid
    ///   tendon stand in for the stretch of a compliant one under load: Thelen 2003's tendon
    ///   strains 3.3 % at Fmax, 13 mm of a gastrocnemius's 0.39 m slack length, a fifth of its
    ///   optimal fiber length;
    /// - ψo, C1, C2 ± 10 % (paper 000 §3.1); lo_m fixed (the scaling symmetry);
    /// - electromechanical delay searched over 0–150 ms in 10 ms steps, and on up to 300 ms
    ///   while the calibration cost still falls at the edge;
    /// - prior weight, activation dynamics and C0's box chosen by 4-fold cross-validation
    ///   inside the calibration trials, among λ ∈ {0.01, 0.1, 1, 10} (N·m)², none / the Lloyd &
    ///   Besier filter with c1 = c2 = −0.5 at 100 Hz, and the three boxes, by the
    ///   one-standard-error rule ([`SelectionRule::OneStandardError`]).
    pub fn preset(name: &str) -> Result<Self, String> {
        match name {
            "karavas2015" => Ok(Self::default()),
            "gait" => Ok(Self {
                preset: "gait".into(),
                bounds: BTreeMap::from([("A".into(), [-3.0, 0.0])]),
                relative_bounds: BTreeMap::from([("Fmax".into(), [0.5, 2.5])]),
                c0_slack_fraction: Some(0.05),
                strength: StrengthTying::PerGroup,
                prior: PriorConfig { weight: 1.0 },
                delay: DelaySearch {
                    min_s: 0.0,
                    max_s: 0.15,
                    step_s: 0.01,
                    limit_s: 0.3,
                },
                selection: SettingsSelection {
                    folds: 4,
                    prior_weights: vec![0.01, 0.1, 1.0, 10.0],
                    rule: SelectionRule::OneStandardError,
                    c0_slack_fractions: vec![0.05, 0.10, 0.15],
                    activation_dynamics: vec![
                        ActivationDynamics::None,
                        ActivationDynamics::SecondOrder {
                            c1: -0.5,
                            c2: -0.5,
                            rate_hz: 100.0,
                        },
                    ],
                },
                ..Self::default()
            }),
            other => Err(format!(
                "preset: unknown preset {other:?} (known: {})",
                PRESETS.join(", ")
            )),
        }
    }

    /// A configuration file: its `preset` (default `karavas2015`) gives every field, and the
    /// file's own keys replace the preset's (tables key by key: `[delay] max_s = 0.2` keeps the
    /// preset's `min_s` and `step_s`). Unknown keys are errors naming the key.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let user: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let preset = match user.get("preset") {
            None => "karavas2015".to_string(),
            Some(toml::Value::String(name)) => name.clone(),
            Some(other) => return Err(format!("preset: expected a string, got {other}")),
        };
        let base = Self::preset(&preset)?;
        let mut merged = toml::Table::try_from(&base).map_err(|e| e.to_string())?;
        merge_tables(&mut merged, user);
        let config: Self = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string())?;
        config.validate()?;
        Ok(config)
    }
}

/// `over`'s keys replace `base`'s, recursing into tables present in both.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// A parameter key `<muscle>.<parameter>` as used in tables and configuration.
pub fn parameter_key(muscle: Muscle, index: usize) -> String {
    format!("{}.{}", muscle.name(), PARAMETER_NAMES[index])
}

/// Whether the configuration entry `entry` (`"A"`, `"activation_shape"`,
/// `"rectus_femoris.C0"`, …) names parameter `index` of `muscle`.
pub fn entry_matches(entry: &str, muscle: Muscle, index: usize) -> bool {
    let names_parameter = |p: &str| p == PARAMETER_NAMES[index] || p == PARAMETER_SYMBOLS[index];
    match entry.split_once('.') {
        Some((m, p)) => Muscle::from_name(m) == Some(muscle) && names_parameter(p),
        None => names_parameter(entry),
    }
}

impl CalibrateConfig {
    /// Checks what serde cannot: ranges, and that every named parameter exists.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.bound_fraction > 0.0 && self.bound_fraction < 1.0) {
            return Err(format!(
                "bound_fraction must be in (0, 1), got {}",
                self.bound_fraction
            ));
        }
        if self.residual_rate_hz.is_nan() || self.residual_rate_hz <= 0.0 {
            return Err(format!(
                "residual_rate_hz must be positive, got {}",
                self.residual_rate_hz
            ));
        }
        if self.starts == 0 {
            return Err("starts must be ≥ 1".into());
        }
        if self.model.tendon != emgpipe_model::TendonModel::Rigid {
            return Err(
                "calibration needs the rigid tendon: the elastic equilibrium is not differentiated"
                    .into(),
            );
        }
        let known = |entry: &str| {
            Muscle::KNOWN
                .iter()
                .any(|&m| (0..7).any(|k| entry_matches(entry, m, k)))
        };
        for (entry, &[a, b]) in &self.relative_bounds {
            if !(a.is_finite() && b.is_finite() && 0.0 < a && a <= 1.0 && 1.0 <= b) {
                return Err(format!(
                    "relative_bounds.{entry}: [{a}, {b}] must be factors with 0 < lower ≤ 1 ≤ upper"
                ));
            }
        }
        if let Some(f) = self.c0_slack_fraction {
            if !(f > 0.0 && f < 1.0) {
                return Err(format!("c0_slack_fraction must be in (0, 1), got {f}"));
            }
        }
        for &f in &self.selection.c0_slack_fractions {
            if !(f > 0.0 && f < 1.0) {
                return Err(format!(
                    "selection.c0_slack_fractions: each must be in (0, 1), got {f}"
                ));
            }
        }
        if !(self.prior.weight.is_finite() && self.prior.weight >= 0.0) {
            return Err(format!(
                "prior.weight must be ≥ 0, got {}",
                self.prior.weight
            ));
        }
        let d = &self.delay;
        if !(d.min_s >= 0.0 && d.max_s >= d.min_s && d.limit_s <= 1.0 && d.step_s > 0.0) {
            return Err(format!(
                "delay: need 0 ≤ min_s ≤ max_s ≤ limit_s ≤ 1 s and step_s > 0, got min_s {}, max_s {}, limit_s {}, step_s {}",
                d.min_s, d.max_s, d.limit_s, d.step_s
            ));
        }
        if d.limit_s < d.max_s {
            return Err(format!(
                "delay.limit_s ({}) must be at least delay.max_s ({})",
                d.limit_s, d.max_s
            ));
        }
        if d.grid().len() > 201 {
            return Err("delay: more than 201 delays in the grid; use a larger step_s".into());
        }
        for (i, dynamics) in std::iter::once(&self.activation_dynamics)
            .chain(&self.selection.activation_dynamics)
            .enumerate()
        {
            let field = if i == 0 {
                "activation_dynamics".to_string()
            } else {
                format!("selection.activation_dynamics[{}]", i - 1)
            };
            match *dynamics {
                ActivationDynamics::None => {}
                ActivationDynamics::SecondOrder { c1, c2, rate_hz } => {
                    if !((-1.0..=0.0).contains(&c1)
                        && c1 > -1.0
                        && (-1.0..=0.0).contains(&c2)
                        && c2 > -1.0)
                    {
                        return Err(format!(
                            "{field}: c1 and c2 must be in (−1, 0], got {c1}, {c2}"
                        ));
                    }
                    if !(rate_hz.is_finite() && rate_hz > 0.0) {
                        return Err(format!("{field}: rate_hz must be positive, got {rate_hz}"));
                    }
                }
                ActivationDynamics::FirstOrder { time_constant_s } => {
                    if !(time_constant_s.is_finite() && time_constant_s > 0.0) {
                        return Err(format!(
                            "{field}: time_constant_s must be positive, got {time_constant_s}"
                        ));
                    }
                }
            }
        }
        if let Some(w) = self
            .selection
            .prior_weights
            .iter()
            .find(|w| !(w.is_finite() && **w >= 0.0))
        {
            return Err(format!("selection.prior_weights: {w} is not a weight ≥ 0"));
        }
        if self.selection.is_active() && self.selection.folds < 2 {
            return Err("selection.folds must be ≥ 2 to cross-validate".into());
        }
        if !PRESETS.contains(&self.preset.as_str()) {
            return Err(format!("preset: unknown preset {:?}", self.preset));
        }
        for entry in self
            .fixed
            .iter()
            .chain(self.bounds.keys())
            .chain(self.relative_bounds.keys())
        {
            if !known(entry) {
                return Err(format!(
                    "unknown parameter {entry:?}: use a symbol ({}) or a name, optionally after `<muscle>.`",
                    PARAMETER_SYMBOLS.join(", ")
                ));
            }
        }
        for (trial, &w) in &self.trial_weights {
            if !(w.is_finite() && w >= 0.0) {
                return Err(format!("trial weight of {trial} must be finite and ≥ 0"));
            }
        }
        if !(self.max_correlation > 0.0 && self.max_correlation <= 1.0) {
            return Err("max_correlation must be in (0, 1]".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod preset_tests {
    use super::*;

    #[test]
    fn the_preset_follows_the_calibration_tasks() {
        assert_eq!(preset_for_tasks(["flexion", "extension"]), "karavas2015");
        assert_eq!(preset_for_tasks(["flexion", "mvc_flexion"]), "karavas2015");
        assert_eq!(preset_for_tasks(["gait"]), "gait");
        assert_eq!(preset_for_tasks(["flexion", "crouch"]), "gait");
        assert_eq!(preset_for_tasks(std::iter::empty()), "karavas2015");
        for name in PRESETS {
            assert!(CalibrateConfig::preset(name).is_ok());
        }
    }
}
