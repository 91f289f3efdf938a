//! Calibration on a synthetic subject: on conditioned data it fits down to the noise floor; on
//! the generator's noise-free torque it gets within 1 % (median) of the truth from nominal;
//! with white noise of known σ added, every parameter it reports as identifiable lies within
//! four of its reported standard errors of the truth, and jointly within the χ² 99.9 % bound.

mod common;
use common::*;

use std::collections::HashMap;

use emgpipe_calibrate::fit::build_layout;
use emgpipe_calibrate::problem::KneeCalibrationProblem;
use emgpipe_calibrate::timing::{append_samples, model_excitations};
use emgpipe_calibrate::{
    calibrate_subject, calibration_trials, read_trial_inputs, ActivationDynamics, CalibrateConfig,
    CalibrationSamples,
};
use emgpipe_model::{Muscle, ParameterSet, PARAMETER_NAMES};
use nalgebra::DVector;

type Values = HashMap<(String, String), f64>;

fn key(m: Muscle, k: usize) -> (String, String) {
    (m.name().to_string(), PARAMETER_NAMES[k].to_string())
}

fn parameter_map(path: &std::path::Path, value: &str) -> Values {
    let t = read_one(path);
    let (m, p, v) = (
        str_column(&t, "muscle"),
        str_column(&t, "parameter"),
        f64_column(&t, value),
    );
    (0..v.len())
        .map(|i| ((m[i].clone(), p[i].clone()), v[i]))
        .collect()
}

fn rmse(problem: &KneeCalibrationProblem, values: &Values) -> f64 {
    let layout = problem.layout;
    let x = DVector::from_iterator(
        layout.columns.len(),
        layout
            .columns
            .iter()
            .map(|c| values[&key(Muscle::PAPER[c[0] / 7], c[0] % 7)] / layout.nominal[c[0]]),
    );
    let r = problem.residuals(&x);
    (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt()
}

#[test]
fn calibration_recovers_identifiable_parameters_and_reaches_the_noise_floor() {
    let (_guard, cohort, out, stdout) = simulated_cohort(5, "run");
    assert!(
        stdout.contains("S01: done") && stdout.contains("calibrate RMSE"),
        "{stdout}"
    );
    let truth = parameter_map(
        &cohort.join("ground_truth/parameters.parquet"),
        "true_value",
    );
    let fitted = parameter_map(
        &out.join("calibrate/calibration_parameters.parquet"),
        "fitted",
    );
    let manifest = emgpipe_io::Manifest::from_path(&cohort.join("manifest.toml")).unwrap();
    let config = CalibrateConfig::default();
    let trials = calibration_trials(&manifest, "S01", &config.split);

    // 1. Conditioned data, as `emgpipe run` calibrated it: the noise floor is the RMSE of the
    // true parameters on the same samples (envelope bias, crosstalk and noise included).
    let nominal_set = ParameterSet::gait2392();
    let layout = build_layout(&nominal_set, &Muscle::PAPER, &config, 0.0).unwrap();
    let mut samples = CalibrationSamples::new(6);
    for (i, t) in trials.iter().enumerate() {
        let path = emgpipe_io::OutputLayout::new(&out).trial_table_path(
            emgpipe_io::Stage::Condition,
            "conditioned",
            "S01",
            &t.id,
        );
        let inputs = read_trial_inputs(&path, &t.id, &Muscle::PAPER, 1.0).unwrap();
        let u = model_excitations(&inputs, 0.0, &ActivationDynamics::None);
        let every = emgpipe_calibrate::decimation(&inputs.time_s, config.residual_rate_hz);
        append_samples(&mut samples, &inputs, i as u32, &u, &[], every, None);
    }
    let problem = KneeCalibrationProblem::new(&samples, &layout, config.model);
    let (rmse_true, rmse_fit) = (rmse(&problem, &truth), rmse(&problem, &fitted));
    println!(
        "conditioned data: RMSE true parameters {rmse_true:.3} N·m, calibrated {rmse_fit:.3} N·m"
    );
    assert!(
        rmse_fit <= rmse_true,
        "calibration ({rmse_fit}) should reach the noise floor ({rmse_true})"
    );

    // 2. Noise-free data (the generator's excitations and model torque): the identifiable
    // parameters come back. lo_m is held at its true value, because the rigid-tendon scaling
    // symmetry makes it unidentifiable (fixed by default, see CalibrateConfig::fixed).
    let mut clean = CalibrationSamples::new(6);
    for (i, t) in trials.iter().enumerate() {
        let g = ground_truth(&cohort, "S01", &t.id);
        let q = f64_column(&g, "knee_angle_rad");
        let qd = f64_column(&g, "knee_velocity_rad_per_s");
        let tau = f64_column(&g, "model_torque_nm");
        let u = muscle_columns(&g, "excitation_");
        let t = f64_column(&g, "time_s");
        for k in (0..q.len()).step_by(emgpipe_calibrate::decimation(&t, config.residual_rate_hz)) {
            let at: Vec<f64> = u.iter().map(|e| e[k]).collect();
            clean.push(&at, &[], q[k], qd[k], tau[k], 1.0, i as u32);
        }
    }
    let mut lo_true_set = nominal_set.clone();
    for r in &mut lo_true_set.muscle {
        r.optimal_fiber_length_m = truth[&key(r.muscle, 2)];
    }
    let clean_layout = build_layout(&lo_true_set, &Muscle::PAPER, &config, 0.0).unwrap();
    let clean_problem = KneeCalibrationProblem::new(&clean, &clean_layout, config.model);
    let nominal_of = &clean_layout.nominal;
    let nominal_values: Values = Muscle::PAPER
        .iter()
        .flat_map(|&m| (0..7).map(move |k| (key(m, k), nominal_of[7 * m.index() + k])))
        .collect();
    assert!(
        rmse(&clean_problem, &truth) < 1e-12,
        "the model is the generator's"
    );
    let rmse_nominal = rmse(&clean_problem, &nominal_values);
    // Noise-free data have an exact zero-cost solution: the default ftol = 1e-8 (scipy's) stops
    // ~1e-2 of the way along flat valleys, so tighten the tolerances to see the recovery itself.
    let mut tight = config.clone();
    tight.solver.cost_tolerance = 1e-14;
    tight.solver.step_tolerance = 1e-14;
    tight.solver.gradient_tolerance = 1e-14;
    tight.solver.max_iterations = 1000;
    let fit = calibrate_subject("S01", vec![], &clean, &clean_layout, &tight).unwrap();
    for s in &fit.starts {
        println!(
            "  start {}: cost {:.3e}, {} iterations, {}",
            s.start, s.final_cost, s.iterations, s.termination
        );
    }
    println!(
        "noise-free data: RMSE nominal {rmse_nominal:.3} N·m, calibrated {:.2e} N·m",
        fit.rmse_nm
    );
    // From 5 N·m at nominal to below 1 % of it.
    assert!(fit.rmse_nm < 0.01 * rmse_nominal, "{}", fit.rmse_nm);
    let mut errors = Vec::new();
    let mut closer_than_nominal = 0;
    for p in fit.parameters.iter().filter(|p| p.free) {
        let t = truth[&key(p.muscle, p.index)];
        let n = p.nominal;
        let error = (p.fitted - t).abs() / t.abs();
        println!(
            "  {:>16} {:>26}: true {t:+.4e} fitted {:+.4e} ({:+.2} %, nominal {:+.2} %) identifiable {}",
            p.muscle.name(),
            PARAMETER_NAMES[p.index],
            p.fitted,
            100.0 * (p.fitted / t - 1.0),
            100.0 * (n / t - 1.0),
            p.identifiable
        );
        if p.identifiable {
            errors.push(error);
            closer_than_nominal += usize::from(error < (n - t).abs() / t.abs());
        }
    }
    // Is the end point a genuine local minimum or a stall? The cost along the straight path from
    // the fit to the truth (cost 0): a stall would fall monotonically, a local minimum rises first.
    let x_of = |values: &dyn Fn(Muscle, usize) -> f64| {
        DVector::from_iterator(
            clean_layout.columns.len(),
            clean_layout
                .columns
                .iter()
                .map(|c| values(Muscle::PAPER[c[0] / 7], c[0] % 7) / clean_layout.nominal[c[0]]),
        )
    };
    let fitted_of: HashMap<(Muscle, usize), f64> = fit
        .parameters
        .iter()
        .map(|p| ((p.muscle, p.index), p.fitted))
        .collect();
    let x_fit = x_of(&|m, k| fitted_of[&(m, k)]);
    let x_true = x_of(&|m, k| truth[&key(m, k)]);
    let cost_at = |x: &DVector<f64>| {
        0.5 * clean_problem
            .residuals(x)
            .iter()
            .map(|r| r * r)
            .sum::<f64>()
    };
    let profile: Vec<f64> = (0..=20)
        .map(|i| cost_at(&(&x_fit + (&x_true - &x_fit) * (i as f64 / 20.0))))
        .collect();
    let shown: Vec<String> = profile.iter().map(|c| format!("{c:.3e}")).collect();
    println!(
        "cost from the fit (0) to the truth (20): {}",
        shown.join(" ")
    );
    // Measured (seed 5): 0.040 rising to 0.071 half-way, then falling to 0: a barrier, so the
    // end point is a separate basin, not a stall of the solver at its bounds.
    let peak = profile.iter().copied().fold(0.0f64, f64::max);
    assert!(
        fit.rmse_nm < 1e-6 || peak > 1.2 * profile[0],
        "no barrier between the fit and the truth: the solver stalled ({shown:?})"
    );
    errors.sort_by(f64::total_cmp);
    let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    println!(
        "{} identifiable parameters: median error {median:.4}, worst {worst:.4}, {closer_than_nominal} closer than nominal",
        errors.len()
    );
    assert!(
        errors.len() >= 20,
        "only {} parameters identifiable",
        errors.len()
    );
    // Truth is drawn within ±8 % of nominal. Measured on seed 5: median 0.6 %, worst 2.5 %
    // (semimembranosus ψo), not solver slack: tightening every tolerance to 1e-14 ends at the
    // same point, a local minimum (cost 0.04 N²·m², RMSE 0.0024 N·m against 2.9 N·m at
    // nominal) where the weakly determined rectus femoris and vastus lateralis pennations sit
    // on their upper bounds and the neighbours absorb the difference (the barrier on the path
    // to the truth is asserted above; 8 starts find basins at 0.04 and 2.6 N²·m², none the
    // truth's 0). So noise-free data give no principled per-parameter tolerance: the worst
    // error is whatever the neighbouring basin's offset is. What is asserted here is the
    // median and that nine in ten identifiable parameters end closer to the truth than the
    // start; the principled check of the estimates is part 3.
    assert!(median < 0.01, "median identifiable error {median}");
    assert!(closer_than_nominal * 10 >= errors.len() * 9);

    // 3. The principled recovery check: the same model torque plus white noise of known σ.
    // Nonlinear least squares is then asymptotically unbiased with covariance σ²·(JᵀJ)⁻¹
    // (Seber & Wild 2003, §2.1), which is what the fit reports as standard errors: a fit in
    // the truth's basin has every identifiable parameter within a few standard errors of the
    // truth, and their joint Mahalanobis distance follows χ² with as many degrees of freedom
    // as there are parameters. A fit in another basin (like the noise-free end point above)
    // fails this unless that basin's offset is inside the noise's own uncertainty.
    // 0.1 N·m, 0.5 % of the torque's RMS: a good dynamometer. At 1 N·m only two parameters
    // remain identifiable (measured): the finding of part 2 that the data pin down few of
    // the 42 gets sharper with noise.
    let sigma_nm = 0.1;
    let mut noisy = clean.clone();
    let mut state = 0x2015_u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    for tau in noisy.measured_torque_nm.iter_mut() {
        // Box–Muller.
        let (a, b) = (uniform(), uniform());
        *tau += sigma_nm * (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos();
    }
    let fit = calibrate_subject("S01", vec![], &noisy, &clean_layout, &config).unwrap();
    println!(
        "noisy data (σ = {sigma_nm} N·m, {} samples): RMSE {:.4} N·m, lag-1 autocorrelation {:.3}",
        noisy.measured_torque_nm.len(),
        fit.rmse_nm,
        fit.uncertainty.lag1_autocorrelation
    );
    // Positions among the free parameters (the order of the fit's covariance).
    let identifiable: Vec<usize> = fit
        .parameters
        .iter()
        .filter(|p| p.free)
        .enumerate()
        .filter(|(_, p)| p.identifiable)
        .map(|(c, _)| c)
        .collect();
    let values_of = |pick: fn(&emgpipe_calibrate::fit::ParameterEstimate) -> f64| {
        fit.parameters
            .iter()
            .map(|p| ((p.muscle, p.index), pick(p)))
            .collect::<HashMap<(Muscle, usize), f64>>()
    };
    let fitted_values = values_of(|p| p.fitted);
    let (worst_z, mahalanobis, chi2_999) =
        consistency(&fit, &identifiable, &truth, &fitted_values, true);
    let k = identifiable.len();
    println!(
        "{k} identifiable: worst |error| {worst_z:.2} standard errors; Mahalanobis² {mahalanobis:.1} (χ²({k}) 99.9 % = {chi2_999:.1})"
    );
    assert!(
        k >= 10,
        "only {k} parameters identifiable at σ = {sigma_nm} (measured 13)"
    );
    // 4 standard errors: a false alarm for one of ~13 normal errors has probability ~0.1 %.
    assert!(
        worst_z < 4.0,
        "an identifiable parameter is {worst_z:.2} standard errors off"
    );
    assert!(
        mahalanobis < chi2_999,
        "jointly {mahalanobis:.1} > χ² 99.9 % {chi2_999:.1}: the fit is not in the truth's basin"
    );
    // The check has teeth: the nominal values (the start, 0–8 % off) fail it.
    let nominal_values = values_of(|p| p.nominal);
    let (nominal_z, nominal_mahalanobis, _) =
        consistency(&fit, &identifiable, &truth, &nominal_values, false);
    println!("nominal values: worst {nominal_z:.1} standard errors, Mahalanobis² {nominal_mahalanobis:.0}");
    assert!(nominal_z > 4.0 && nominal_mahalanobis > chi2_999);
    // The noise floor: the fit explains the data down to the added noise.
    assert!(fit.rmse_nm < sigma_nm * 1.01, "{}", fit.rmse_nm);
}

/// How far `values` are from the truth in the fit's own uncertainty, over the identifiable
/// free parameters: the largest |error| / standard error, the Mahalanobis distance² of the
/// normalized errors under the fit's covariance (correlation × standard errors), and the χ²
/// 99.9 % quantile for that many degrees of freedom (Wilson–Hilferty, z = 3.090).
fn consistency(
    fit: &emgpipe_calibrate::fit::SubjectCalibration,
    identifiable: &[usize],
    truth: &Values,
    values: &HashMap<(Muscle, usize), f64>,
    print: bool,
) -> (f64, f64, f64) {
    let free: Vec<&emgpipe_calibrate::fit::ParameterEstimate> =
        fit.parameters.iter().filter(|p| p.free).collect();
    let mut worst: f64 = 0.0;
    let mut normalized_error = Vec::new();
    let mut se = Vec::new();
    for &c in identifiable {
        let p = free[c];
        let t = truth[&key(p.muscle, p.index)];
        let v = values[&(p.muscle, p.index)];
        let z = (v - t) / p.standard_error.expect("free parameters have one");
        if print {
            println!(
                "  {:>16} {:>26}: error {:+.3} %, {z:+.2} standard errors",
                p.muscle.name(),
                PARAMETER_NAMES[p.index],
                100.0 * (v / t - 1.0)
            );
        }
        worst = worst.max(z.abs());
        normalized_error.push((v - t) / p.nominal);
        se.push(fit.uncertainty.normalized_standard_error[c]);
    }
    let k = identifiable.len();
    let covariance = nalgebra::DMatrix::from_fn(k, k, |i, j| {
        fit.uncertainty.correlation[(identifiable[i], identifiable[j])] * se[i] * se[j]
    });
    let e = DVector::from_column_slice(&normalized_error);
    let inverse = covariance.try_inverse().expect("positive definite");
    let mahalanobis = (e.transpose() * inverse * &e)[0];
    let dof = k as f64;
    let h = 2.0 / (9.0 * dof);
    (
        worst,
        mahalanobis,
        dof * (1.0 - h + 3.090 * h.sqrt()).powi(3),
    )
}

/// Recovery with the gait model: ten units with two-joint geometry (the committed
/// `datasets/ceinmsrt-nominal.toml`), true group strengths off nominal, envelopes driving the
/// model 80 ms late through the Lloyd & Besier filter, hip and ankle moving (their part of the
/// fiber velocity included), noise-free torque. The delay search finds
/// the delay exactly and the fit the strength factors.
#[test]
fn gait_calibration_recovers_a_known_delay_and_the_group_strengths() {
    use emgpipe_calibrate::timing::{model_excitations, TrialInputs};
    use emgpipe_calibrate::{calibrate_from_inputs, config::SettingsSelection};
    let nominal =
        ParameterSet::from_path(&repo_root().join("datasets/ceinmsrt-nominal.toml")).unwrap();
    let strength = |m: Muscle| match m.strength_group() {
        "quadriceps" => 1.3,
        "hamstrings" => 0.8,
        _ => 1.15,
    };
    let mut truth = nominal.clone();
    for r in &mut truth.muscle {
        r.max_isometric_force_n *= strength(r.muscle);
    }
    let dynamics = ActivationDynamics::SecondOrder {
        c1: -0.5,
        c2: -0.5,
        rate_hz: 100.0,
    };
    let (delay_s, rate, n) = (0.08, 100.0, 4000);
    let time: Vec<f64> = (0..n).map(|i| i as f64 / rate).collect();
    let w = 2.0 * std::f64::consts::PI * 0.9;
    let knee: Vec<f64> = time.iter().map(|t| 0.6 + 0.5 * (w * t).sin()).collect();
    let knee_velocity: Vec<f64> = time.iter().map(|t| 0.5 * w * (w * t).cos()).collect();
    let hip: Vec<f64> = time
        .iter()
        .map(|t| 0.2 + 0.35 * (w * t + 1.0).sin())
        .collect();
    let hip_velocity: Vec<f64> = time
        .iter()
        .map(|t| 0.35 * w * (w * t + 1.0).cos())
        .collect();
    let ankle: Vec<f64> = time.iter().map(|t| 0.15 * (w * t - 0.7).sin()).collect();
    let ankle_velocity: Vec<f64> = time
        .iter()
        .map(|t| 0.15 * w * (w * t - 0.7).cos())
        .collect();
    let envelopes: Vec<Vec<f64>> = (0..10)
        .map(|u| {
            let (a, b) = (0.37 + 0.11 * u as f64, 1.3 + 0.07 * u as f64);
            time.iter()
                .map(|t| 0.2 + 0.12 * (a * w * t + u as f64).sin().abs() + 0.08 * (b * t).sin())
                .collect()
        })
        .collect();
    let mut trial = TrialInputs {
        trial_id: "synthetic".into(),
        time_s: time.clone(),
        knee_angle_rad: knee.clone(),
        knee_velocity_rad_per_s: knee_velocity.clone(),
        human_torque_nm: vec![0.0; n],
        interpolated: vec![false; n],
        in_window: Vec::new(),
        second_joint_rad: [Some(hip.clone()), Some(ankle.clone())],
        second_joint_velocity_rad_per_s: [Some(hip_velocity.clone()), Some(ankle_velocity.clone())],
        emg: envelopes,
        measured_geometry: Vec::new(),
        weight: 1.0,
    };
    let driven = model_excitations(&trial, delay_s, &dynamics);
    let model = truth.model(Default::default());
    trial.human_torque_nm = (0..n)
        .map(|i| {
            let u: Vec<f64> = driven.iter().map(|e| e[i]).collect();
            if u.iter().any(|v| !v.is_finite()) {
                return f64::NAN; // before the delay: no input yet
            }
            // The second joints move too: their part of each unit's dl_mt/dt enters f(v).
            let offsets: Vec<_> = model
                .units
                .iter()
                .map(|unit| {
                    let (phi, phi_dot) = match unit.geometry.joint {
                        Some(emgpipe_model::SecondJoint::HipFlexion) => (hip[i], hip_velocity[i]),
                        Some(emgpipe_model::SecondJoint::AnkleAngle) => {
                            (ankle[i], ankle_velocity[i])
                        }
                        None => (0.0, 0.0),
                    };
                    unit.geometry.offset_moving(knee[i], phi, phi_dot)
                })
                .collect();
            model
                .evaluate_with_offsets(&u, knee[i], knee_velocity[i], &offsets)
                .torque_nm
        })
        .collect();
    let mut config = CalibrateConfig::preset("gait").unwrap();
    config.prior.weight = 0.0; // noise-free data: plain least squares
    config.activation_dynamics = dynamics;
    config.selection = SettingsSelection {
        prior_weights: vec![],
        activation_dynamics: vec![],
        c0_slack_fractions: vec![],
        ..config.selection
    };
    config.starts = 1;
    let fit = calibrate_from_inputs("S", &[trial], &nominal, &config).unwrap();
    println!(
        "delay {} ms, RMSE {:.2e} N·m, profile {:?}",
        1e3 * fit.timing.delay_s,
        fit.rmse_nm,
        fit.delay_profile
            .iter()
            .map(|p| (p.delay_s, p.mean_squared_residual))
            .collect::<Vec<_>>()
    );
    assert!(
        (fit.timing.delay_s - delay_s).abs() < 1e-9,
        "delay {}",
        fit.timing.delay_s
    );
    assert!(fit.rmse_nm < 0.05, "RMSE {}", fit.rmse_nm);
    for (m, p) in fit.muscles.iter().zip(&fit.fitted) {
        let factor = p.max_isometric_force_n / nominal.record(*m).unwrap().max_isometric_force_n;
        assert!(
            (factor / strength(*m) - 1.0).abs() < 0.01,
            "{}: strength {factor}",
            m.name()
        );
    }
}
