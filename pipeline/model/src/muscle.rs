//! One muscle–tendon unit: contraction dynamics of paper 000 Eq. 2–5.

use serde::{Deserialize, Serialize};

use crate::activation::activation_from_excitation;
use crate::curves::CurveShapes;
use crate::geometry::{GeometryExtension, GeometryOffset, LengthPolynomial};
use crate::Scalar;

/// The knee-spanning muscle–tendon units the model knows: the six thigh muscles of paper 000
/// (§2, Fig. 1) first, in the project's fixed order, then the other knee-spanning units of
/// OpenSim's gait2392 that gait data need (the gastrocnemii flex the knee in stance and swing;
/// vastus intermedius and the biceps femoris short head have no surface electrode of their own
/// and are driven by a neighbour's channel, `also_drives` in the manifest).
///
/// A nominal parameter file names the units a subject's model has; the paper's six are the
/// default set of the Table 1 protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Muscle {
    /// Rectus femoris: knee extensor, also a hip flexor.
    RectusFemoris,
    /// Vastus medialis: knee extensor.
    VastusMedialis,
    /// Vastus lateralis: knee extensor.
    VastusLateralis,
    /// Biceps femoris (long head): knee flexor, also a hip extensor.
    BicepsFemoris,
    /// Semimembranosus: knee flexor, also a hip extensor.
    Semimembranosus,
    /// Semitendinosus: knee flexor, also a hip extensor.
    Semitendinosus,
    /// Vastus intermedius: knee extensor (no surface electrode reaches it).
    VastusIntermedius,
    /// Biceps femoris short head: knee flexor, uniarticular.
    BicepsFemorisShortHead,
    /// Gastrocnemius medialis: knee flexor, also an ankle plantar flexor.
    GastrocnemiusMedialis,
    /// Gastrocnemius lateralis: knee flexor, also an ankle plantar flexor.
    GastrocnemiusLateralis,
}

/// Which side of the knee a muscle acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MuscleGroup {
    /// Extends the knee.
    Extensor,
    /// Flexes the knee.
    Flexor,
}

/// The joint besides the knee that a biarticular unit crosses (gait2392 coordinates, radians):
/// its angle enters the unit's muscle–tendon length (the multi-joint extension of Eq. 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SecondJoint {
    /// `hip_flexion_r`, flexion positive.
    HipFlexion,
    /// `ankle_angle_r`, dorsiflexion positive.
    AnkleAngle,
}

impl SecondJoint {
    /// Both second joints, in index order.
    pub const ALL: [SecondJoint; 2] = [SecondJoint::HipFlexion, SecondJoint::AnkleAngle];

    /// The snake_case name used in files, tables (`<name>_rad`) and manifests.
    pub fn name(self) -> &'static str {
        match self {
            SecondJoint::HipFlexion => "hip_flexion",
            SecondJoint::AnkleAngle => "ankle_angle",
        }
    }

    /// The joint whose [`SecondJoint::name`] is `name`.
    pub fn from_name(name: &str) -> Option<SecondJoint> {
        SecondJoint::ALL.into_iter().find(|j| j.name() == name)
    }

    /// The joint's index in per-joint arrays.
    pub fn index(self) -> usize {
        self as usize
    }
}

impl Muscle {
    /// The six muscles of paper 000, in the order of the Table 1 protocol's tables and arrays:
    /// the first six of [`Muscle::KNOWN`].
    pub const PAPER: [Muscle; 6] = {
        let k = Self::KNOWN;
        [k[0], k[1], k[2], k[3], k[4], k[5]]
    };

    /// Every unit the model knows, in [`Muscle::index`] order (the paper's six first).
    pub const KNOWN: [Muscle; 10] = [
        Muscle::RectusFemoris,
        Muscle::VastusMedialis,
        Muscle::VastusLateralis,
        Muscle::BicepsFemoris,
        Muscle::Semimembranosus,
        Muscle::Semitendinosus,
        Muscle::VastusIntermedius,
        Muscle::BicepsFemorisShortHead,
        Muscle::GastrocnemiusMedialis,
        Muscle::GastrocnemiusLateralis,
    ];

    /// The snake_case name used in files and tables, e.g. `rectus_femoris`.
    pub fn name(self) -> &'static str {
        match self {
            Muscle::RectusFemoris => "rectus_femoris",
            Muscle::VastusMedialis => "vastus_medialis",
            Muscle::VastusLateralis => "vastus_lateralis",
            Muscle::BicepsFemoris => "biceps_femoris",
            Muscle::Semimembranosus => "semimembranosus",
            Muscle::Semitendinosus => "semitendinosus",
            Muscle::VastusIntermedius => "vastus_intermedius",
            Muscle::BicepsFemorisShortHead => "biceps_femoris_short_head",
            Muscle::GastrocnemiusMedialis => "gastrocnemius_medialis",
            Muscle::GastrocnemiusLateralis => "gastrocnemius_lateralis",
        }
    }

    /// The abbreviation: paper 000's for its six (RF, VM, VL, BF, SM, ST), the usual ones for
    /// the others (VI, BFsh, GM, GL).
    pub fn abbreviation(self) -> &'static str {
        match self {
            Muscle::RectusFemoris => "RF",
            Muscle::VastusMedialis => "VM",
            Muscle::VastusLateralis => "VL",
            Muscle::BicepsFemoris => "BF",
            Muscle::Semimembranosus => "SM",
            Muscle::Semitendinosus => "ST",
            Muscle::VastusIntermedius => "VI",
            Muscle::BicepsFemorisShortHead => "BFsh",
            Muscle::GastrocnemiusMedialis => "GM",
            Muscle::GastrocnemiusLateralis => "GL",
        }
    }

    /// The unit's name in OpenSim's gait2392 and CEINMS subject files, without the side suffix.
    pub fn gait2392_name(self) -> &'static str {
        match self {
            Muscle::RectusFemoris => "rect_fem",
            Muscle::VastusMedialis => "vas_med",
            Muscle::VastusLateralis => "vas_lat",
            Muscle::BicepsFemoris => "bifemlh",
            Muscle::Semimembranosus => "semimem",
            Muscle::Semitendinosus => "semiten",
            Muscle::VastusIntermedius => "vas_int",
            Muscle::BicepsFemorisShortHead => "bifemsh",
            Muscle::GastrocnemiusMedialis => "med_gas",
            Muscle::GastrocnemiusLateralis => "lat_gas",
        }
    }

    /// The muscle named `name` (its snake_case name or its abbreviation, e.g. `rf`).
    pub fn from_name(name: &str) -> Option<Muscle> {
        Muscle::KNOWN
            .into_iter()
            .find(|m| m.name() == name || m.abbreviation().eq_ignore_ascii_case(name))
    }

    /// Which side of the knee the muscle acts on.
    pub fn group(self) -> MuscleGroup {
        match self {
            Muscle::RectusFemoris
            | Muscle::VastusMedialis
            | Muscle::VastusLateralis
            | Muscle::VastusIntermedius => MuscleGroup::Extensor,
            _ => MuscleGroup::Flexor,
        }
    }

    /// The other joint the unit crosses, if any: the hip for rectus femoris and the
    /// long hamstrings, the ankle for the gastrocnemii.
    pub fn second_joint(self) -> Option<SecondJoint> {
        match self {
            Muscle::RectusFemoris
            | Muscle::BicepsFemoris
            | Muscle::Semimembranosus
            | Muscle::Semitendinosus => Some(SecondJoint::HipFlexion),
            Muscle::GastrocnemiusMedialis | Muscle::GastrocnemiusLateralis => {
                Some(SecondJoint::AnkleAngle)
            }
            _ => None,
        }
    }

    /// The anatomical group whose units share one strength factor when calibration ties them:
    /// `quadriceps`, `hamstrings` (with the biceps femoris short head) or `gastrocnemii`.
    pub fn strength_group(self) -> &'static str {
        match self {
            Muscle::RectusFemoris
            | Muscle::VastusMedialis
            | Muscle::VastusLateralis
            | Muscle::VastusIntermedius => "quadriceps",
            Muscle::BicepsFemoris
            | Muscle::BicepsFemorisShortHead
            | Muscle::Semimembranosus
            | Muscle::Semitendinosus => "hamstrings",
            Muscle::GastrocnemiusMedialis | Muscle::GastrocnemiusLateralis => "gastrocnemii",
        }
    }

    /// Position in [`Muscle::KNOWN`] (and, for the paper's six, in [`Muscle::PAPER`]).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The seven parameters of one muscle that paper 000 §3.1 re-identifies per subject.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MuscleParameters {
    /// F^max [N], maximum isometric fiber force.
    pub max_isometric_force_n: f64,
    /// ψ_o [rad], pennation angle at the optimal fiber length.
    pub pennation_at_optimal_rad: f64,
    /// l_o^m [m], optimal fiber length at full activation.
    pub optimal_fiber_length_m: f64,
    /// A, the non-linear shape factor of Eq. 1, in (−3, 0).
    pub activation_shape: f64,
    /// C0, C1, C2 of Eq. 6.
    pub length: LengthPolynomial,
}

/// Names of the seven calibrated parameters, in the order of [`MuscleParameters::to_array`].
pub const PARAMETER_NAMES: [&str; 7] = [
    "max_isometric_force_n",
    "pennation_at_optimal_rad",
    "optimal_fiber_length_m",
    "activation_shape",
    "length_c0_m",
    "length_c1_m_per_rad",
    "length_c2_m_per_rad2",
];

/// The paper's symbols for the same seven parameters.
pub const PARAMETER_SYMBOLS: [&str; 7] = ["Fmax", "psi_o", "lo_m", "A", "C0", "C1", "C2"];

impl MuscleParameters {
    /// The parameters in [`PARAMETER_NAMES`] order.
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.max_isometric_force_n,
            self.pennation_at_optimal_rad,
            self.optimal_fiber_length_m,
            self.activation_shape,
            self.length.c0_m,
            self.length.c1_m_per_rad,
            self.length.c2_m_per_rad2,
        ]
    }

    /// The parameters from an array in [`PARAMETER_NAMES`] order.
    pub fn from_array(values: [f64; 7]) -> Self {
        Self {
            max_isometric_force_n: values[0],
            pennation_at_optimal_rad: values[1],
            optimal_fiber_length_m: values[2],
            activation_shape: values[3],
            length: LengthPolynomial {
                c0_m: values[4],
                c1_m_per_rad: values[5],
                c2_m_per_rad2: values[6],
            },
        }
    }
}

/// How the tendon is modelled (paper 000 Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TendonModel {
    /// Tendon length fixed at its slack length: `l_m·cos ψ = l_mt − l_s^t`. The default: Eq. 2
    /// gives the muscle–tendon force from fiber quantities alone and Eq. 5 only recovers the
    /// tendon length, which is the rigid-tendon reading; it is also what the paper's
    /// quasi-static calibration can support and what keeps calibration cheap.
    #[default]
    Rigid,
    /// Thelen (2003) tendon in static force equilibrium with the fiber (velocity ignored),
    /// solved by bisection on the fiber length along the tendon.
    Elastic,
}

/// Fixed modelling choices shared by all muscles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelOptions {
    /// γ of Eq. 4, the fractional change of optimal fiber length with activation (15 %, paper 000).
    pub optimal_length_activation_gain: f64,
    /// How the tendon is modelled.
    pub tendon: TendonModel,
    /// Whether f(v) of Eq. 2 uses the fiber velocity; off, f(v) ≡ 1 (isometric reading).
    pub use_force_velocity: bool,
    /// The force–length and force–velocity curves' shapes.
    pub curves: CurveShapes,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self {
            optimal_length_activation_gain: 0.15,
            tendon: TendonModel::Rigid,
            use_force_velocity: true,
            curves: CurveShapes::default(),
        }
    }
}

/// A muscle with its calibrated parameters and its fixed inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleTendonUnit {
    /// Which muscle.
    pub muscle: Muscle,
    /// Its calibrated parameters (the seven of Eq. 1–7).
    pub parameters: MuscleParameters,
    /// l_s^t [m], a fixed input (not calibrated in paper 000).
    pub tendon_slack_length_m: f64,
    /// Fixed terms of Eq. 6 beyond C0–C2 (a second joint, higher knee powers); empty for the
    /// paper's form.
    #[serde(default)]
    pub geometry: GeometryExtension,
}

/// Everything Eq. 1–5 and 7 say about one muscle at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MuscleState {
    /// a, Eq. 1.
    pub activation: f64,
    /// l_mt [m], Eq. 6.
    pub muscle_tendon_length_m: f64,
    /// l_m [m].
    pub fiber_length_m: f64,
    /// l_m / l_o(a), with the activation-dependent optimal length of Eq. 4.
    pub normalized_fiber_length: f64,
    /// ṽ = (dl_m/dt) / (v_max · l_o), negative when shortening.
    pub normalized_fiber_velocity: f64,
    /// ψ [rad], Eq. 3.
    pub pennation_rad: f64,
    /// l_t [m], Eq. 5.
    pub tendon_length_m: f64,
    /// F_mt [N], Eq. 2.
    pub force_n: f64,
    /// r [m], Eq. 7–8.
    pub moment_arm_m: f64,
    /// τ_i = −F·r [N·m], flexion positive.
    pub flexion_torque_nm: f64,
    /// The fiber would be shorter than its width allows (l_mt ≤ l_s^t): no force.
    pub slack: bool,
}

impl MuscleTendonUnit {
    /// Evaluates Eq. 1–5 and 7 for processed EMG `excitation` at the given knee angle and velocity
    /// (radians, flexion positive).
    pub fn evaluate(
        &self,
        options: &ModelOptions,
        excitation: f64,
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
    ) -> MuscleState {
        self.evaluate_at(
            options,
            excitation,
            knee_angle_rad,
            knee_velocity_rad_per_s,
            self.geometry.offset(knee_angle_rad, 0.0),
        )
    }

    /// [`MuscleTendonUnit::evaluate`] with the second joint's contribution to Eq. 6–7 given
    /// (from [`GeometryExtension::offset`] at the instant's joint angles).
    pub fn evaluate_at(
        &self,
        options: &ModelOptions,
        excitation: f64,
        knee_angle_rad: f64,
        knee_velocity_rad_per_s: f64,
        offset: GeometryOffset,
    ) -> MuscleState {
        let p = &self.parameters;
        let activation = activation_from_excitation(excitation, p.activation_shape);
        let muscle_tendon_length_m = p.length.length_m(knee_angle_rad) + offset.length_m;
        let moment_arm_m = p.length.moment_arm_m(knee_angle_rad) + offset.moment_arm_m;
        let mut state = MuscleState {
            activation,
            muscle_tendon_length_m,
            moment_arm_m,
            ..MuscleState::default()
        };
        let free_length = muscle_tendon_length_m - self.tendon_slack_length_m;
        if free_length <= 0.0 {
            state.slack = true;
            state.tendon_length_m = muscle_tendon_length_m;
            return state;
        }
        let along_tendon = match options.tendon {
            TendonModel::Rigid => free_length,
            TendonModel::Elastic => {
                self.elastic_equilibrium(options, activation, muscle_tendon_length_m)
            }
        };
        let (fiber_length_m, cos_pennation, pennation_rad) = self.fiber_geometry(along_tendon);
        // Eq. 4: the optimal length grows as activation falls (Huijing; Lloyd & Besier 2003).
        let optimal_now = p.optimal_fiber_length_m
            * (options.optimal_length_activation_gain * (1.0 - activation) + 1.0);
        let normalized_fiber_length = fiber_length_m / optimal_now;
        let normalized_fiber_velocity =
            if options.use_force_velocity && options.tendon == TendonModel::Rigid {
                // Rigid tendon: dl_m/dt = cos ψ · dl_mt/dt = cos ψ · (r · dθ/dt + the second
                // joint's part). Added as a separate product so that without a second joint
                // (+ 0.0) the value is the knee-only one bit for bit.
                (cos_pennation * moment_arm_m * knee_velocity_rad_per_s
                    + cos_pennation * offset.length_rate_m_per_s)
                    / (options.curves.max_contraction_velocity_per_s * p.optimal_fiber_length_m)
            } else {
                0.0
            };
        let force_n = self.fiber_force(
            options,
            activation,
            normalized_fiber_length,
            normalized_fiber_velocity,
            cos_pennation,
        );
        state.fiber_length_m = fiber_length_m;
        state.normalized_fiber_length = normalized_fiber_length;
        state.normalized_fiber_velocity = normalized_fiber_velocity;
        state.pennation_rad = pennation_rad;
        state.tendon_length_m = muscle_tendon_length_m - along_tendon; // Eq. 5
        state.force_n = force_n;
        state.flexion_torque_nm = -force_n * moment_arm_m;
        state
    }

    /// Eq. 3 with constant fiber width `l_o·sin ψ_o`: fiber length, cos ψ and ψ for a given fiber
    /// projection on the tendon line.
    fn fiber_geometry(&self, along_tendon_m: f64) -> (f64, f64, f64) {
        let p = &self.parameters;
        let width = p.optimal_fiber_length_m * p.pennation_at_optimal_rad.sin();
        let fiber_length = along_tendon_m.hypot(width);
        (
            fiber_length,
            along_tendon_m / fiber_length,
            width.atan2(along_tendon_m),
        )
    }

    /// Eq. 2: `F = F_max·[f(l)·f(v)·a + f_p(l)]·cos ψ`.
    fn fiber_force(
        &self,
        options: &ModelOptions,
        activation: f64,
        normalized_length: f64,
        normalized_velocity: f64,
        cos_pennation: f64,
    ) -> f64 {
        let c = &options.curves;
        let velocity_factor = c.force_velocity(normalized_velocity, activation);
        self.parameters.max_isometric_force_n
            * (c.active_force_length(normalized_length) * velocity_factor * activation
                + c.passive_force_length(normalized_length))
            * cos_pennation
    }

    /// Fiber projection on the tendon line where fiber and Thelen tendon carry the same force.
    /// The residual is non-negative at a slack tendon and negative near a collapsed fiber, so
    /// bisection is safe where Newton could leave the bracket.
    fn elastic_equilibrium(&self, options: &ModelOptions, activation: f64, mt_length: f64) -> f64 {
        let p = &self.parameters;
        let slack = self.tendon_slack_length_m;
        let optimal_now = p.optimal_fiber_length_m
            * (options.optimal_length_activation_gain * (1.0 - activation) + 1.0);
        let residual = |along: f64| {
            let (fiber_length, cos_pennation, _) = self.fiber_geometry(along);
            let muscle = self.fiber_force(
                options,
                activation,
                fiber_length / optimal_now,
                0.0,
                cos_pennation,
            );
            let strain = (mt_length - along - slack) / slack;
            muscle - p.max_isometric_force_n * options.curves.tendon_force(strain)
        };
        let low = 1e-6 * p.optimal_fiber_length_m;
        if residual(low) >= 0.0 {
            return low;
        }
        let (low, high) = crate::roots::bisect(low, mt_length - slack, 80, 0.0, |along| {
            residual(along) >= 0.0
        });
        0.5 * (low + high)
    }
}

/// Where a unit works at one sample: its excitation, the knee's angle and velocity, and the
/// fixed multi-joint terms of Eq. 6 there. The scalar counterpart of the lane kernel's
/// [`crate::batch::SampleLanes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// u(t) of Eq. 1 (after any delay).
    pub excitation: f64,
    /// θ, flexion positive [rad].
    pub knee_angle_rad: f64,
    /// dθ/dt [rad/s].
    pub knee_velocity_rad_per_s: f64,
    /// The second joint's part of Eq. 6–7 ([`GeometryOffset::NONE`] in the paper's form).
    pub offset: GeometryOffset,
}

/// τ_i = −F·r of one muscle (Eq. 1–8 with the rigid tendon) as a function of its seven
/// parameters in the order of [`PARAMETER_NAMES`], generic over [`Scalar`] so that a dual number
/// yields ∂τ_i/∂p exactly. With `f64` it equals [`MuscleTendonUnit::evaluate`]'s
/// `flexion_torque_nm` for [`TendonModel::Rigid`] to rounding (the tests hold it to 1e-12
/// relative: `hypot` there, `sqrt` of the sum of squares here, because dual numbers have no
/// `hypot`).
///
/// Only the rigid tendon is differentiable this way: the elastic equilibrium is a root found by
/// bisection, whose derivative would need the implicit-function theorem.
pub fn rigid_tendon_flexion_torque<T: Scalar>(
    parameters: &[T; 7],
    tendon_slack_length_m: f64,
    options: &ModelOptions,
    at: OperatingPoint,
) -> T {
    let [max_force, pennation_at_optimal, optimal_length, shape, c0, c1, c2] = *parameters;
    let q = at.knee_angle_rad;
    let activation = activation_from_excitation(at.excitation, shape);
    // Eq. 6 and its derivative, Eq. 7-8, plus the fixed multi-joint terms (0 in the paper's
    // form, and x + 0.0 is x bit for bit).
    let muscle_tendon_length = c0 + (c1 + c2 * q) * q + at.offset.length_m;
    let moment_arm = c1 + c2 * (2.0 * q) + at.offset.moment_arm_m;
    let along_tendon = muscle_tendon_length - tendon_slack_length_m;
    if along_tendon <= 0.0 {
        return T::from(0.0);
    }
    // Eq. 3 with constant fiber width.
    let width = optimal_length * pennation_at_optimal.sin();
    let fiber_length = (along_tendon * along_tendon + width * width).sqrt();
    let cos_pennation = along_tendon / fiber_length;
    // Eq. 4.
    let optimal_now =
        optimal_length * ((-activation + 1.0) * options.optimal_length_activation_gain + 1.0);
    let normalized_length = fiber_length / optimal_now;
    let normalized_velocity = if options.use_force_velocity {
        (cos_pennation * moment_arm * at.knee_velocity_rad_per_s
            + cos_pennation * at.offset.length_rate_m_per_s)
            / (optimal_length * options.curves.max_contraction_velocity_per_s)
    } else {
        T::from(0.0)
    };
    let c = &options.curves;
    // Eq. 2.
    let force = max_force
        * (c.active_force_length(normalized_length)
            * c.force_velocity(normalized_velocity, activation)
            * activation
            + c.passive_force_length(normalized_length))
        * cos_pennation;
    -force * moment_arm
}

/// [`rigid_tendon_flexion_torque`] and its gradient with respect to the seven parameters,
/// differentiated by hand (chain rule through Eq. 1–8 and the Thelen curves) for speed: about
/// five times fewer operations than the 7-component dual number, which carries every
/// derivative through every operation. The tests hold it to the dual-number result. It is the
/// scalar reference of the calibration's lane kernel ([`crate::batch`]), which computes the
/// [`GradientConstants`] once per unit and evaluation instead of once per sample.
pub fn rigid_tendon_flexion_torque_gradient(
    parameters: &[f64; 7],
    tendon_slack_length_m: f64,
    options: &ModelOptions,
    at: OperatingPoint,
) -> (f64, [f64; 7]) {
    const FMAX: usize = 0;
    const PSI: usize = 1;
    const LO: usize = 2;
    const SHAPE: usize = 3;
    const C0: usize = 4;
    const C1: usize = 5;
    const C2: usize = 6;
    let [max_force, _, optimal_length, shape, c0, c1, c2] = *parameters;
    let constants = &GradientConstants::new(parameters, options);
    let q = at.knee_angle_rad;
    let u = at.excitation;
    // Eq. 1 and ∂a/∂A.
    let (activation, d_activation) = if shape.abs() < 1e-9 {
        (u, 0.0)
    } else {
        let denominator = constants.exp_m1_shape;
        let numerator = (shape * u).exp_m1();
        let a = numerator / denominator;
        // e^(A·u) as expm1 + 1: one transcendental fewer per sample, for a derivative only.
        let da = (u * (numerator + 1.0) * denominator - numerator * constants.exp_shape)
            / (denominator * denominator);
        (a, da)
    };
    let muscle_tendon_length = c0 + (c1 + c2 * q) * q + at.offset.length_m;
    let moment_arm = c1 + c2 * (2.0 * q) + at.offset.moment_arm_m;
    let along = muscle_tendon_length - tendon_slack_length_m;
    if along <= 0.0 {
        return (0.0, [0.0; 7]);
    }
    // Derivatives are 7-vectors; most entries are structurally zero.
    let mut d_along = [0.0; 7];
    d_along[C0] = 1.0;
    d_along[C1] = q;
    d_along[C2] = q * q;
    let mut d_moment_arm = [0.0; 7];
    d_moment_arm[C1] = 1.0;
    d_moment_arm[C2] = 2.0 * q;
    let (sin_psi, cos_psi) = (constants.sin_pennation, constants.cos_pennation);
    let width = optimal_length * sin_psi;
    let mut d_width = [0.0; 7];
    d_width[LO] = sin_psi;
    d_width[PSI] = optimal_length * cos_psi;
    let fiber = (along * along + width * width).sqrt();
    // The derivative lanes multiply by reciprocals: a division costs several multiplies, and
    // most lanes are structural zeros the compiler cannot drop (0/x is not always 0).
    let inverse_fiber = 1.0 / fiber;
    let d_fiber: [f64; 7] =
        std::array::from_fn(|k| (along * d_along[k] + width * d_width[k]) * inverse_fiber);
    let cos_pennation = along / fiber;
    let inverse_fiber_squared = inverse_fiber * inverse_fiber;
    let d_cos: [f64; 7] =
        std::array::from_fn(|k| (d_along[k] * fiber - along * d_fiber[k]) * inverse_fiber_squared);
    let gamma = options.optimal_length_activation_gain;
    let stretch = (-activation + 1.0) * gamma + 1.0;
    let optimal_now = optimal_length * stretch;
    let mut d_optimal_now = [0.0; 7];
    d_optimal_now[LO] = stretch;
    d_optimal_now[SHAPE] = -optimal_length * gamma * d_activation;
    let normalized_length = fiber / optimal_now;
    let inverse_optimal_squared = 1.0 / (optimal_now * optimal_now);
    let d_length: [f64; 7] = std::array::from_fn(|k| {
        (d_fiber[k] * optimal_now - fiber * d_optimal_now[k]) * inverse_optimal_squared
    });
    let c = &options.curves;
    let (normalized_velocity, d_velocity) = if options.use_force_velocity {
        let scale =
            at.knee_velocity_rad_per_s / (optimal_length * c.max_contraction_velocity_per_s);
        // The second joint's part of dl_mt/dt (0 without one: then v and dv are the
        // knee-only values bit for bit).
        let rate =
            at.offset.length_rate_m_per_s / (optimal_length * c.max_contraction_velocity_per_s);
        let v = cos_pennation * moment_arm * scale + cos_pennation * rate;
        let mut dv: [f64; 7] = std::array::from_fn(|k| {
            (d_cos[k] * moment_arm + cos_pennation * d_moment_arm[k]) * scale + d_cos[k] * rate
        });
        dv[LO] -= v / optimal_length;
        (v, dv)
    } else {
        (0.0, [0.0; 7])
    };
    let mut d_act = [0.0; 7];
    d_act[SHAPE] = d_activation;
    // Thelen curves and their derivatives in l̃, ṽ, a.
    let active = c.active_force_length(normalized_length);
    let d_active_dl = active * (-2.0 * (normalized_length - 1.0) / c.active_force_length_width);
    let (passive, d_passive_dl) = if normalized_length <= 1.0 {
        (0.0, 0.0)
    } else {
        let k = c.passive_shape_factor;
        let e = c.passive_strain_at_max_force;
        let x = (normalized_length - 1.0) * k / e;
        let grown = x.exp_m1();
        (
            grown / constants.exp_m1_passive_shape,
            (grown + 1.0) * k / e / constants.exp_m1_passive_shape,
        )
    };
    let (bounded, d_bounded) = if activation < 0.0 {
        (0.0, 0.0)
    } else if activation > 1.0 {
        (1.0, 0.0)
    } else {
        (activation, 1.0)
    };
    let cc = bounded * 0.75 + 0.25;
    let d_cc: [f64; 7] = std::array::from_fn(|k| 0.75 * d_bounded * d_act[k]);
    let af = c.force_velocity_shape_factor;
    let v = normalized_velocity;
    let (velocity_factor, d_velocity_factor): (f64, [f64; 7]) = if v <= 0.0 {
        if v <= -cc {
            (0.0, [0.0; 7])
        } else {
            let (num, den) = (cc + v, cc - v / af);
            let (inverse_den_squared, inverse_af) = (1.0 / (den * den), 1.0 / af);
            (
                num / den,
                std::array::from_fn(|k| {
                    let dn = d_cc[k] + d_velocity[k];
                    let dd = d_cc[k] - d_velocity[k] * inverse_af;
                    (dn * den - num * dd) * inverse_den_squared
                }),
            )
        }
    } else {
        let f_len = c.max_eccentric_force;
        let slope = (2.0 + 2.0 / af) / (f_len - 1.0);
        let kk = v * slope;
        let (num, den) = (cc + kk * f_len, cc + kk);
        let inverse_den_squared = 1.0 / (den * den);
        (
            num / den,
            std::array::from_fn(|k| {
                let dk = d_velocity[k] * slope;
                let dn = d_cc[k] + dk * f_len;
                let dd = d_cc[k] + dk;
                (dn * den - num * dd) * inverse_den_squared
            }),
        )
    };
    // Eq. 2 and τ = −F·r.
    let shape_term = active * velocity_factor * activation + passive;
    let force = max_force * shape_term * cos_pennation;
    let torque = -force * moment_arm;
    let gradient = std::array::from_fn(|k| {
        let d_shape_term = d_active_dl * d_length[k] * velocity_factor * activation
            + active * d_velocity_factor[k] * activation
            + active * velocity_factor * d_act[k]
            + d_passive_dl * d_length[k];
        let mut d_force = max_force * (d_shape_term * cos_pennation + shape_term * d_cos[k]);
        if k == FMAX {
            d_force += shape_term * cos_pennation;
        }
        -(d_force * moment_arm + force * d_moment_arm[k])
    });
    (torque, gradient)
}

/// The parts of [`rigid_tendon_flexion_torque_gradient`] that depend on the parameters alone
/// (exp(A), exp(A) − 1, sin/cos ψo, the passive curve's e^k − 1): a calibration evaluates the
/// gradient at every sample with the same parameters, so these transcendental calls — half of
/// those per sample — are made once per muscle and evaluation instead. Same values, same results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientConstants {
    pub(crate) exp_m1_shape: f64,
    pub(crate) exp_shape: f64,
    pub(crate) sin_pennation: f64,
    pub(crate) cos_pennation: f64,
    pub(crate) exp_m1_passive_shape: f64,
}

impl GradientConstants {
    /// The constants of one unit's gradient, from its seven parameters.
    pub fn new(parameters: &[f64; 7], options: &ModelOptions) -> Self {
        let (sin_pennation, cos_pennation) = parameters[1].sin_cos();
        Self {
            exp_m1_shape: parameters[3].exp_m1(),
            exp_shape: parameters[3].exp(),
            sin_pennation,
            cos_pennation,
            exp_m1_passive_shape: options.curves.passive_shape_factor.exp_m1(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ModelOptions, ParameterSet};
    use num_dual::DualSVec64;

    /// Excitations, angles and velocities that cover rest, shortening, lengthening and the
    /// passive region.
    /// Half of them with a multi-joint geometry offset (a second joint's contribution).
    fn operating_points() -> Vec<OperatingPoint> {
        let mut points = Vec::new();
        for &u in &[0.0, 0.05, 0.4, 1.0] {
            for &deg in &[2.0_f64, 35.0, 80.0, 115.0] {
                for (k, &qd) in [-3.0, -0.2, 0.0, 0.5, 4.0].iter().enumerate() {
                    let offset = if (k + points.len()) % 2 == 0 {
                        GeometryOffset::NONE
                    } else {
                        GeometryOffset {
                            length_m: 0.011,
                            moment_arm_m: -0.003,
                            length_rate_m_per_s: 0.04,
                        }
                    };
                    points.push(OperatingPoint {
                        excitation: u,
                        knee_angle_rad: deg.to_radians(),
                        knee_velocity_rad_per_s: qd,
                        offset,
                    });
                }
            }
        }
        points
    }

    /// τ and ∂τ/∂p at one operating point, by the 7-component dual number: the reference the
    /// hand gradient is held to, itself held to central differences.
    fn dual_torque(
        p: &[f64; 7],
        unit: &MuscleTendonUnit,
        options: &ModelOptions,
        at: OperatingPoint,
    ) -> (f64, nalgebra::SVector<f64, 7>) {
        let dual: [DualSVec64<7>; 7] =
            std::array::from_fn(|k| DualSVec64::from_re(p[k]).derivative(k));
        let torque = rigid_tendon_flexion_torque(&dual, unit.tendon_slack_length_m, options, at);
        let gradient = torque
            .eps
            .unwrap_generic(nalgebra::Const::<7>, nalgebra::Const::<1>);
        (torque.re, gradient)
    }

    #[test]
    fn generic_kernel_equals_evaluate() {
        let model = ParameterSet::gait2392().model(ModelOptions::default());
        for unit in &model.units {
            let p = unit.parameters.to_array();
            for point in operating_points() {
                let expected = unit
                    .evaluate_at(
                        &model.options,
                        point.excitation,
                        point.knee_angle_rad,
                        point.knee_velocity_rad_per_s,
                        point.offset,
                    )
                    .flexion_torque_nm;
                let got = rigid_tendon_flexion_torque(
                    &p,
                    unit.tendon_slack_length_m,
                    &model.options,
                    point,
                );
                assert!(
                    (got - expected).abs() <= 1e-12 * expected.abs().max(1e-3),
                    "{:?} at {point:?}: {got} vs {expected}",
                    unit.muscle
                );
            }
        }
    }

    #[test]
    fn hand_gradient_equals_the_dual_number_gradient() {
        let model = ParameterSet::gait2392().model(ModelOptions::default());
        for unit in &model.units {
            let mut p = unit.parameters.to_array();
            // Off-nominal too, and a non-zero pennation for the biceps femoris.
            for (k, v) in p.iter_mut().enumerate() {
                *v *= 1.0 + 0.03 * (k as f64 - 3.0) / 3.0;
            }
            p[1] = p[1].max(0.05);
            for point in operating_points() {
                let (reference, expected) = dual_torque(&p, unit, &model.options, point);
                let (torque, gradient) = rigid_tendon_flexion_torque_gradient(
                    &p,
                    unit.tendon_slack_length_m,
                    &model.options,
                    point,
                );
                assert!((torque - reference).abs() <= 1e-12 * reference.abs().max(1e-3));
                let scale = expected.amax().max(1e-9);
                for k in 0..7 {
                    assert!(
                        (gradient[k] - expected[k]).abs() <= 1e-10 * scale,
                        "{:?} ∂τ/∂{} at {point:?}: hand {} vs dual {}",
                        unit.muscle,
                        PARAMETER_NAMES[k],
                        gradient[k],
                        expected[k]
                    );
                }
            }
        }
    }

    #[test]
    fn dual_gradient_equals_central_differences() {
        let model = ParameterSet::gait2392().model(ModelOptions::default());
        let mut checked = 0;
        for unit in &model.units {
            let p = unit.parameters.to_array();
            for point in operating_points() {
                let (torque, gradient) = dual_torque(&p, unit, &model.options, point);
                for k in 0..7 {
                    let h = 1e-6 * p[k].abs().max(1e-2);
                    let at = |delta: f64| {
                        let mut shifted = p;
                        shifted[k] += delta;
                        rigid_tendon_flexion_torque(
                            &shifted,
                            unit.tendon_slack_length_m,
                            &model.options,
                            point,
                        )
                    };
                    let fd = (at(h) - at(-h)) / (2.0 * h);
                    // Central differences are O(h²) accurate, plus rounding of about
                    // ε·|τ|/h; kinks of f(v) at ṽ = 0 and of the passive curve at l̃ = 1 are
                    // avoided by the operating points.
                    let tolerance =
                        1e-5 * fd.abs().max(gradient[k].abs()) + 1e-12 * torque.abs() / h;
                    assert!(
                        (gradient[k] - fd).abs() <= tolerance,
                        "{:?} ∂τ/∂{} at {point:?}: dual {} vs fd {fd}",
                        unit.muscle,
                        PARAMETER_NAMES[k],
                        gradient[k]
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 6 * 80 * 7);
    }
}
