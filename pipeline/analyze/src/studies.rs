//! The studies the configuration names, as typed rows: the tele-impedance loop's Bode data,
//! peaks, poles and quadratic stability (paper 000 §6.2–6.3, Fig. 11–12), and each OFAC case's
//! design map, optimum and μ curves (paper 001 §3–7). [`analyze`] runs them.

use emgpipe_replay::plant::Gravity;
use emgpipe_replay::vswing::VSwing;
use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::config::{OfacAnalysis, Published, TeleImpedanceAnalysis};
use crate::lmi::{self, largest_stable_range, QuadraticStability};
use crate::mu::UncertaintyReading;
use crate::ofac::{self, DesignPoint, OfacDesign};
use crate::teleimpedance::{self, DampingSign, GainSide};
use crate::{poly, AnalyzeConfig, AnalyzeError};

/// One Bode point.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseRow {
    /// `tele_impedance` or `ofac`.
    pub study: &'static str,
    /// The transfer function: `x_h_over_x_eq`, `x_h_over_tau_h`, `x_h_over_tau_g`, `ofac_unassisted` or `ofac_assisted`.
    pub transfer: &'static str,
    /// The OFAC case and reading, `<case>/<reading>`.
    pub case: Option<String>,
    /// K_c [N·m/rad] (tele-impedance).
    pub active_stiffness_nm_per_rad: Option<f64>,
    /// K_s [N·m/rad] (tele-impedance).
    pub series_stiffness_nm_per_rad: Option<f64>,
    /// α (OFAC).
    pub alpha: Option<f64>,
    /// β [s] (OFAC).
    pub beta_s: Option<f64>,
    /// ω [rad/s].
    pub omega_rad_per_s: f64,
    /// |H(jω)| [dB].
    pub magnitude_db: f64,
    /// arg H(jω) [deg].
    pub phase_deg: f64,
}

/// The resonant peak of X_h/X_eq for one K_c (Fig. 11's reading).
#[derive(Debug, Clone, PartialEq)]
pub struct PeakRow {
    /// K_c [N·m/rad].
    pub active_stiffness_nm_per_rad: f64,
    /// The peak's frequency [rad/s].
    pub peak_omega_rad_per_s: f64,
    /// The peak's height [dB].
    pub peak_db: f64,
}

/// One closed-loop pole of the tele-impedance loop (Fig. 12).
#[derive(Debug, Clone, PartialEq)]
pub struct PoleRow {
    /// K_c [N·m/rad].
    pub active_stiffness_nm_per_rad: f64,
    /// K_s [N·m/rad].
    pub series_stiffness_nm_per_rad: f64,
    /// Real part [1/s].
    pub real: f64,
    /// Imaginary part [rad/s].
    pub imag: f64,
    /// Whether it belongs to the dominant pair (the two poles nearest the imaginary axis).
    pub dominant: bool,
    /// ω_n of its pair [rad/s].
    pub natural_frequency_rad_per_s: f64,
    /// ζ of its pair.
    pub damping_ratio: f64,
}

/// The quadratic stability of K_c ∈ [K_min, K_max] under one reading of the printed signs (§6.3).
#[derive(Debug, Clone, PartialEq)]
pub struct StabilityRow {
    /// The gravity reading.
    pub gravity: Gravity,
    /// The damping-sign reading.
    pub damping_sign: DampingSign,
    /// Where K_c acts.
    pub gain_side: GainSide,
    /// K_min [N·m/rad].
    pub min_stiffness_nm_per_rad: f64,
    /// K_max [N·m/rad].
    pub max_stiffness_nm_per_rad: f64,
    /// The LMI's verdict and its certificate.
    pub result: lmi::QuadraticStabilityResult,
    /// The largest K_max with [K_min, K_max] quadratically stable (None: not even K_min), and
    /// whether it hit the search limit.
    pub largest_stable_max_nm_per_rad: Option<f64>,
    /// The bisection's upper limit [N·m/rad].
    pub search_limit_nm_per_rad: f64,
    /// The most destabilizing periodic switch between K_min and K_max found: (monodromy
    /// spectral radius, dwell at K_min, dwell at K_max).
    pub switching: (f64, f64, f64),
}

/// μ for robust stability and performance at one frequency of one design.
#[derive(Debug, Clone, PartialEq)]
pub struct MuRow {
    /// The OFAC case.
    pub case: String,
    /// The reading of Δ.
    pub reading: UncertaintyReading,
    /// α of the design.
    pub alpha: f64,
    /// β [s] of the design.
    pub beta_s: f64,
    /// ω [rad/s].
    pub omega_rad_per_s: f64,
    /// μ_Δh(M₁₁ᵃ).
    pub robust_stability: f64,
    /// μ_Δp(Mᵒ).
    pub robust_performance: f64,
}

/// The optimum of Eq. 14 for one case and reading.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignRow {
    /// The OFAC case.
    pub case: String,
    /// The reading of Δ.
    pub reading: UncertaintyReading,
    /// The best feasible (α, β); `None` when none is.
    pub optimum: Option<DesignPoint>,
    /// The paper's result for the case, when it prints one.
    pub published: Option<Published>,
    /// The paper's (α, β) evaluated under this case, when published.
    pub at_published: Option<DesignPoint>,
}

/// Everything [`analyze`] computes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Analysis {
    /// Bode data (Fig. 11; OFAC's admittances).
    pub responses: Vec<ResponseRow>,
    /// Resonant peaks over K_c.
    pub peaks: Vec<PeakRow>,
    /// Closed-loop poles over K_c and K_s (Fig. 12).
    pub poles: Vec<PoleRow>,
    /// Quadratic stability per reading.
    pub stability: Vec<StabilityRow>,
    /// μ curves of each optimum.
    pub mu: Vec<MuRow>,
    /// Every grid point of each design: (case, reading, point).
    pub design_map: Vec<(String, UncertaintyReading, DesignPoint)>,
    /// The optimum of each case and reading.
    pub designs: Vec<DesignRow>,
}

fn tele_impedance(config: &TeleImpedanceAnalysis, out: &mut Analysis) -> Result<(), AnalyzeError> {
    let l = config.loop_for(Gravity::Off, DampingSign::Eq32);
    let omegas = poly::log_grid(
        config.omega_min_rad_per_s,
        config.omega_max_rad_per_s,
        config.omega_points,
    );
    let k_s = config.plant.series_stiffness_nm_per_rad;
    for &k_c in &config.bode_stiffnesses_nm_per_rad {
        for (transfer, h) in [
            ("x_h_over_x_eq", l.knee_over_equilibrium(k_c)),
            ("x_h_over_tau_h", l.knee_over_human_torque(k_c)),
            ("x_h_over_tau_g", l.knee_over_gravity_torque(k_c)),
        ] {
            for (&w, (db, deg)) in omegas.iter().zip(poly::bode(&h, &omegas)) {
                out.responses.push(ResponseRow {
                    study: "tele_impedance",
                    transfer,
                    case: None,
                    active_stiffness_nm_per_rad: Some(k_c),
                    series_stiffness_nm_per_rad: Some(k_s),
                    alpha: None,
                    beta_s: None,
                    omega_rad_per_s: w,
                    magnitude_db: db,
                    phase_deg: deg,
                });
            }
        }
        let (w, db) = teleimpedance::resonant_peak(&l.knee_over_equilibrium(k_c), &omegas);
        out.peaks.push(PeakRow {
            active_stiffness_nm_per_rad: k_c,
            peak_omega_rad_per_s: w,
            peak_db: db,
        });
    }
    for &k_s in &config.series_stiffnesses_nm_per_rad {
        for &k_c in &config.pole_stiffnesses_nm_per_rad {
            let pair = l.dominant_pair(k_c, k_s);
            let mut plant = l;
            plant.plant.series_stiffness_nm_per_rad = k_s;
            for p in plant.characteristic(k_c).roots() {
                let dominant = pair.poles.iter().any(|d| (d - p).norm() == 0.0);
                out.poles.push(PoleRow {
                    active_stiffness_nm_per_rad: k_c,
                    series_stiffness_nm_per_rad: k_s,
                    real: p.re,
                    imag: p.im,
                    dominant,
                    natural_frequency_rad_per_s: pair.natural_frequency_rad_per_s,
                    damping_ratio: pair.damping_ratio,
                });
            }
        }
    }
    let solver = QuadraticStability::default();
    let readings: Vec<(Gravity, DampingSign)> = config
        .lmi_gravity
        .iter()
        .flat_map(|g| config.lmi_damping_signs.iter().map(move |d| (*g, *d)))
        .collect();
    let rows: Result<Vec<StabilityRow>, String> = readings
        .par_iter()
        .map(|&(gravity, damping_sign)| {
            let l = config.loop_for(gravity, damping_sign);
            let a = |k: f64| DMatrix::from_column_slice(4, 4, l.state_matrix(k).as_slice());
            let (k_min, k_max) = (
                config.lmi_min_stiffness_nm_per_rad,
                config.lmi_max_stiffness_nm_per_rad,
            );
            let result = solver.solve(&[a(k_min), a(k_max)])?;
            let switching = lmi::periodic_switching_growth(
                &l.state_matrix(k_min),
                &l.state_matrix(k_max),
                1e-3,
                10.0,
                80,
            );
            let largest = largest_stable_range(
                &solver,
                &a,
                k_min,
                config.lmi_search_limit_nm_per_rad,
                config.lmi_bisection_steps,
            )?;
            Ok(StabilityRow {
                gravity,
                damping_sign,
                gain_side: config.gain_side,
                min_stiffness_nm_per_rad: k_min,
                max_stiffness_nm_per_rad: k_max,
                result,
                largest_stable_max_nm_per_rad: largest.map(|(k, _)| k),
                search_limit_nm_per_rad: config.lmi_search_limit_nm_per_rad,
                switching,
            })
        })
        .collect();
    out.stability = rows.map_err(AnalyzeError::Solver)?;
    Ok(())
}

fn ofac_studies(config: &OfacAnalysis, out: &mut Analysis) {
    let vswing = VSwing::new(config.parameters).linearized();
    for case in &config.cases {
        let plant = case.linear_plant.map_or(vswing, |p| p.linear());
        for reading in &config.readings {
            let d = OfacDesign {
                reading: *reading,
                ..case.design
            };
            let map: Vec<DesignPoint> = ofac::design_grid(&d)
                .par_iter()
                .map(|&(a, b)| ofac::evaluate(&plant, &d, a, b))
                .collect();
            let optimum = ofac::optimize(&plant, &d, &map);
            let at_published = case
                .published
                .and_then(|p| Some(ofac::evaluate(&plant, &d, p.alpha?, p.beta_s?)));
            out.design_map
                .extend(map.iter().map(|p| (case.name.clone(), *reading, *p)));
            if let Some(best) = &optimum {
                // The nominal and assisted admittances at the optimum (Fig. 13).
                let omegas = poly::log_grid(0.1, 1000.0, 400);
                for (transfer, coefficients) in [
                    ("ofac_unassisted", plant.unassisted()),
                    ("ofac_assisted", plant.assisted(best.alpha, best.beta_s)),
                ] {
                    for &w in &omegas {
                        let (mag, phase) = ofac::admittance(coefficients, w);
                        out.responses.push(ResponseRow {
                            study: "ofac",
                            transfer,
                            case: Some(format!("{}/{}", case.name, reading.name())),
                            active_stiffness_nm_per_rad: None,
                            series_stiffness_nm_per_rad: None,
                            alpha: Some(best.alpha),
                            beta_s: Some(best.beta_s),
                            omega_rad_per_s: w,
                            magnitude_db: 20.0 * mag.log10(),
                            phase_deg: phase.to_degrees(),
                        });
                    }
                }
                for (w, rs, rp) in ofac::mu_curves(&plant, &d, *reading, best.alpha, best.beta_s) {
                    out.mu.push(MuRow {
                        case: case.name.clone(),
                        reading: *reading,
                        alpha: best.alpha,
                        beta_s: best.beta_s,
                        omega_rad_per_s: w,
                        robust_stability: rs,
                        robust_performance: rp,
                    });
                }
            }
            out.designs.push(DesignRow {
                case: case.name.clone(),
                reading: *reading,
                optimum,
                published: case.published,
                at_published,
            });
        }
    }
}

/// The pure core: every configured study.
pub fn analyze(config: &AnalyzeConfig) -> Result<Analysis, AnalyzeError> {
    config.validate().map_err(AnalyzeError::Config)?;
    let mut out = Analysis::default();
    if config.tele_impedance.enabled {
        tele_impedance(&config.tele_impedance, &mut out)?;
    }
    if config.ofac.enabled {
        ofac_studies(&config.ofac, &mut out);
    }
    Ok(out)
}
