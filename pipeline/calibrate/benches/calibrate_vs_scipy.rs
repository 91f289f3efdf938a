//! Benchmark: the calibration problem solved by emgpipe's trust-region reflective solver and by
//! `scipy.optimize.least_squares(method='trf')` on the identical exported problem (samples,
//! model, start, bounds, tolerances), in one run, printing both costs and the time ratio. Two
//! cases:
//! - `paper`: paper 000's six units, knee-only Eq. 6, ±10 % boxes (the `karavas2015` preset);
//! - `gait`: the ten units of `datasets/ceinmsrt-nominal.toml` with their two-joint geometry
//!   (each sample's offsets of length, moment arm and the second joint's part of the velocity),
//!   envelopes 80 ms late through the Lloyd & Besier filter, the `gait` preset's boxes with one
//!   strength factor per muscle group (tied columns) and its Gaussian prior (λ = 0.1, rows
//!   appended for scipy): the final problem of a gait calibration at its chosen delay.
//!
//! ```sh
//! cargo bench -p emgpipe-calibrate --bench calibrate_vs_scipy            # 100 000 residuals
//! EMGPIPE_BENCH_SAMPLES=20000 cargo bench -p emgpipe-calibrate --bench calibrate_vs_scipy
//! EMGPIPE_BENCH_CASES=gait cargo bench -p emgpipe-calibrate --bench calibrate_vs_scipy
//! ```
//! Needs python3 with numpy and scipy (`pip install numpy scipy`); without them only the Rust
//! side runs and the ratio is not printed.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use argmin::core::{Executor, State};
use emgpipe_calibrate::fit::{build_layout, set_prior};
use emgpipe_calibrate::problem::{CalibrationSamples, KneeCalibrationProblem, ParameterLayout};
use emgpipe_calibrate::solver::TrustRegionReflective;
use emgpipe_calibrate::timing::{model_excitations, TrialInputs};
use emgpipe_calibrate::ActivationDynamics;
use emgpipe_calibrate::CalibrateConfig;
use emgpipe_model::{
    model_with_parameters, Muscle, MuscleGroup, MuscleParameters, ParameterSet, SecondJoint,
};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Quasi-static calibration-like samples: slow knee excursions with co-contracting muscles,
/// torque from a "true" model 5 % off nominal plus 0.5 N·m noise.
fn samples(m: usize, set: &ParameterSet) -> CalibrationSamples {
    let mut rng = ChaCha8Rng::seed_from_u64(2015);
    let nominal = set.paper_parameters().unwrap();
    let truth: [MuscleParameters; 6] = std::array::from_fn(|i| {
        let p = nominal[i].to_array();
        MuscleParameters::from_array(std::array::from_fn(|k| {
            if k == 2 {
                p[k] // lo_m is held at nominal by the default configuration
            } else {
                p[k] * (1.0 + 0.05 * ((7 * i + k) as f64 * 1.3).sin())
            }
        }))
    });
    let model = model_with_parameters(
        &truth,
        &set.paper_tendon_slack_lengths_m().unwrap(),
        Default::default(),
    );
    let mut s = CalibrationSamples::new(6);
    for i in 0..m {
        let t = i as f64 * 0.01; // 100 Hz
        let trial = (i / 800) as u32;
        let flexion = trial.is_multiple_of(2);
        let q = if flexion {
            0.15 + 0.9 * (0.5 - 0.5 * (t * 0.8).cos())
        } else {
            1.57 - 1.0 * (0.5 - 0.5 * (t * 0.8).cos())
        };
        let qd = if flexion { 0.36 } else { -0.4 } * (t * 0.8).sin();
        let level = 0.1 + 0.25 * (0.5 - 0.5 * (t * 0.8).cos());
        let u: [f64; 6] = std::array::from_fn(|k| {
            let agonist = (Muscle::PAPER[k].group() == MuscleGroup::Flexor) == flexion;
            let base = if agonist { level } else { 0.03 };
            (base * (1.0 + 0.1 * (t * (1.0 + k as f64)).sin())).clamp(0.0, 1.0)
        });
        let torque = model.evaluate(&u, q, qd).torque_nm + 0.5 * (rng.random::<f64>() - 0.5) * 3.46;
        s.push(&u, &[], q, qd, torque, 1.0, trial);
    }
    s
}

/// Gait-like samples for the ten-unit set: a 1 Hz stride of knee, hip and ankle, envelopes in
/// bursts, delayed 80 ms and filtered (Lloyd & Besier), torque from a "true" model with group
/// strengths off nominal, plus 0.5 N·m noise. Rows without input yet (the delay) are dropped.
fn gait_samples(m: usize, set: &ParameterSet) -> CalibrationSamples {
    let mut rng = ChaCha8Rng::seed_from_u64(2016);
    let mut truth = set.clone();
    for r in &mut truth.muscle {
        r.max_isometric_force_n *= match r.muscle.strength_group() {
            "quadriceps" => 1.3,
            "hamstrings" => 0.8,
            _ => 1.15,
        };
    }
    let model = truth.model(Default::default());
    let rate = 100.0;
    let n = m + 8;
    let w = 2.0 * std::f64::consts::PI;
    let time: Vec<f64> = (0..n).map(|i| i as f64 / rate).collect();
    let wave = |a: f64, b: f64, phase: f64| -> (Vec<f64>, Vec<f64>) {
        time.iter()
            .map(|t| (a + b * (w * t + phase).sin(), b * w * (w * t + phase).cos()))
            .unzip()
    };
    let (knee, knee_velocity) = wave(0.6, 0.5, 0.0);
    let (hip, hip_velocity) = wave(0.15, 0.35, 1.0);
    let (ankle, ankle_velocity) = wave(0.0, 0.2, -0.7);
    let units = set.muscles();
    let envelopes: Vec<Vec<f64>> = (0..units.len())
        .map(|u| {
            let phase = 0.6 * u as f64;
            time.iter()
                .map(|t| 0.05 + 0.3 * (0.5 + 0.5 * (w * t + phase).sin()).powi(3))
                .collect()
        })
        .collect();
    let trial = TrialInputs {
        trial_id: "bench".into(),
        time_s: time.clone(),
        knee_angle_rad: knee.clone(),
        knee_velocity_rad_per_s: knee_velocity.clone(),
        emg: envelopes,
        ..TrialInputs::default()
    };
    let dynamics = ActivationDynamics::SecondOrder {
        c1: -0.5,
        c2: -0.5,
        rate_hz: 100.0,
    };
    let driven = model_excitations(&trial, 0.08, &dynamics);
    let mut s = CalibrationSamples::new(units.len());
    for i in 0..n {
        let u: Vec<f64> = driven.iter().map(|e| e[i]).collect();
        if u.iter().any(|v| !v.is_finite()) || s.len() == m {
            continue;
        }
        let offsets: Vec<_> = model
            .units
            .iter()
            .map(|unit| {
                let (phi, phi_dot) = match unit.geometry.joint {
                    Some(SecondJoint::HipFlexion) => (hip[i], hip_velocity[i]),
                    Some(SecondJoint::AnkleAngle) => (ankle[i], ankle_velocity[i]),
                    None => (0.0, 0.0),
                };
                unit.geometry.offset_moving(knee[i], phi, phi_dot)
            })
            .collect();
        let torque = model
            .evaluate_with_offsets(&u, knee[i], knee_velocity[i], &offsets)
            .torque_nm
            + 0.5 * (rng.random::<f64>() - 0.5) * 3.46;
        s.push(&u, &offsets, knee[i], knee_velocity[i], torque, 1.0, 0);
    }
    s
}

fn write_f64(path: &Path, values: impl IntoIterator<Item = f64>) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for v in values {
        f.write_all(&v.to_le_bytes()).unwrap();
    }
}

fn main() {
    println!("{}", emgpipe_io::machine::describe());
    let m: usize = emgpipe_io::machine::bench_setting("EMGPIPE_BENCH_SAMPLES", 100_000);
    let cases = std::env::var("EMGPIPE_BENCH_CASES").unwrap_or_else(|_| "paper,gait".into());
    for case in cases.split(',') {
        match case {
            "paper" => {
                let set = ParameterSet::gait2392();
                let config = CalibrateConfig::default();
                let layout = build_layout(&set, &Muscle::PAPER, &config, 0.0).unwrap();
                run_case(
                    "paper",
                    "six units, knee-only Eq. 6, start = nominal, ±10 % boxes",
                    &samples(m, &set),
                    &layout,
                    &config,
                );
            }
            "gait" => {
                let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../../datasets/ceinmsrt-nominal.toml");
                let set = ParameterSet::from_path(&path).unwrap();
                let mut config = CalibrateConfig::preset("gait").unwrap();
                config.c0_slack_fraction = Some(0.15);
                let s = gait_samples(m, &set);
                let mut layout = build_layout(&set, &set.muscles(), &config, 0.0).unwrap();
                set_prior(&mut layout, 0.1, s.weight.iter().sum());
                run_case(
                    "gait",
                    "ten units, two-joint Eq. 6 with the second joints' velocity, delay 80 ms, Lloyd & Besier filter, group strengths tied, prior λ = 0.1, C0 ±15 % of the slack length",
                    &s,
                    &layout,
                    &config,
                );
            }
            other => println!("unknown case {other:?} (known: paper, gait)"),
        }
    }
}

/// Exports one problem, solves it with emgpipe (all cores, one) and scipy, prints the ratio.
fn run_case(
    name: &str,
    what: &str,
    s: &CalibrationSamples,
    layout: &ParameterLayout,
    config: &CalibrateConfig,
) {
    let m = s.len();
    let units = layout.units();
    let n = layout.columns.len();
    let (lower, upper) = layout.normalized_bounds();
    let x0 = DVector::from_element(n, 1.0);
    let settings = config.solver;
    let max_evaluations = 100 * (n as u64 + 1);

    // Export.
    let dir = tempfile::tempdir().unwrap();
    let problem = KneeCalibrationProblem::new(s, layout, config.model);
    let rows = m.min(2000);
    let (jacobian, _) = problem.jacobian_rows(&x0, 0, rows);
    write_f64(
        &dir.path().join("jacobian_at_start.f64"),
        (0..rows)
            .flat_map(|r| (0..n).map(move |c| (r, c)))
            .map(|(r, c)| jacobian[(r, c)]),
    );
    let mut columns: Vec<Vec<f64>> = (0..units)
        .map(|k| (0..s.len()).map(|i| s.excitations_at(i)[k]).collect())
        .collect();
    columns.push(s.knee_angle_rad.clone());
    columns.push(s.knee_velocity_rad_per_s.clone());
    columns.push(s.measured_torque_nm.clone());
    columns.push(s.weight.clone());
    if !s.offsets.is_empty() {
        for part in 0..3 {
            for k in 0..units {
                columns.push(
                    (0..m)
                        .map(|i| {
                            let o = s.offset(i, k);
                            [o.length_m, o.moment_arm_m, o.length_rate_m_per_s][part]
                        })
                        .collect(),
                );
            }
        }
    }
    write_f64(
        &dir.path().join("samples.f64"),
        columns.into_iter().flatten(),
    );
    let curves = config.model.curves;
    let meta = serde_json::json!({
        "samples": m,
        "units": units,
        "offsets": !s.offsets.is_empty(),
        "nominal": layout.nominal.to_vec(),
        "columns": layout.columns,
        "prior_precision": layout.prior_precision,
        "lower": lower.as_slice(),
        "upper": upper.as_slice(),
        "x0": x0.as_slice(),
        "tendon_slack_lengths_m": layout.tendon_slack_lengths_m.to_vec(),
        "extensor": layout.muscles.iter().map(|m| m.group() == MuscleGroup::Extensor).collect::<Vec<_>>(),
        "curves": {
            "gamma": config.model.optimal_length_activation_gain,
            "vmax": curves.max_contraction_velocity_per_s,
            "width": curves.active_force_length_width,
            "kpe": curves.passive_shape_factor,
            "e0": curves.passive_strain_at_max_force,
            "af": curves.force_velocity_shape_factor,
            "flen": curves.max_eccentric_force,
        },
        "solver": {
            "cost_tolerance": settings.cost_tolerance,
            "step_tolerance": settings.step_tolerance,
            "gradient_tolerance": settings.gradient_tolerance,
            "max_evaluations": max_evaluations,
        },
    });
    std::fs::write(dir.path().join("problem.json"), meta.to_string()).unwrap();

    // emgpipe, on all cores and on one.
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let solver = TrustRegionReflective::new(lower.clone(), upper.clone())
                .unwrap()
                .with_max_evaluations(max_evaluations)
                .unwrap();
            let started = Instant::now();
            let result =
                Executor::new(KneeCalibrationProblem::new(s, layout, config.model), solver)
                    .configure(|state| state.param(x0.clone()).max_iters(10_000))
                    .run()
                    .unwrap();
            let elapsed = started.elapsed().as_secs_f64();
            let reason = result.state.get_termination_reason().cloned();
            (
                result.state.get_best_cost(),
                result.state.get_iter(),
                (
                    result.solver.cost_evaluations(),
                    result.solver.jacobian_evaluations(),
                ),
                elapsed,
                reason,
            )
        })
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("\n== case {name}: {m} residuals, {n} free parameters; {what}");
    let (cost_all, iterations, evaluations, time_all, reason) = run(cores);
    println!(
        "emgpipe trf ({cores} threads): cost {cost_all:.10e}, {iterations} iterations, {} cost evaluations, {} Jacobians (at every trial point), {time_all:.3} s ({reason:?})",
        evaluations.0, evaluations.1
    );
    let (cost_one, _, _, time_one, _) = run(1);
    println!("emgpipe trf (1 thread):  cost {cost_one:.10e}, {time_one:.3} s");

    if std::env::var("EMGPIPE_BENCH_PEER").as_deref() == Ok("0") {
        println!("scipy peer not run (EMGPIPE_BENCH_PEER=0)");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/calibrate_scipy.py");
    let line = match emgpipe_io::machine::python_peer(&script, &[dir.path()]) {
        Ok(line) => line,
        Err(why) => {
            println!("scipy peer {why}");
            return;
        }
    };
    let peer: serde_json::Value =
        serde_json::from_str(line.trim()).expect("scipy peer prints JSON");
    let cost_scipy = peer["cost"].as_f64().unwrap();
    let time_scipy = peer["time_s"].as_f64().unwrap();
    println!(
        "scipy {} least_squares trf (numpy {}): cost {cost_scipy:.10e}, {} evaluations, {} Jacobians, {time_scipy:.3} s ({})",
        peer["scipy"].as_str().unwrap_or("?"),
        peer["numpy"].as_str().unwrap_or("?"),
        peer["nfev"],
        peer["njev"],
        peer["message"].as_str().unwrap_or("")
    );
    println!(
        "Jacobian at the start, numpy ({}) vs emgpipe: max relative difference {:.2e}; the {} numpy code agrees to {:.2e}",
        peer["jacobian"].as_str().unwrap_or("?"),
        peer["jacobian_max_relative_difference"]
            .as_f64()
            .unwrap_or(f64::NAN),
        peer["other_jacobian"].as_str().unwrap_or("?"),
        peer["other_jacobian_max_relative_difference"]
            .as_f64()
            .unwrap_or(f64::NAN)
    );
    println!(
        "scipy per iteration: one numpy residual + Jacobian evaluation {:.2} s ({} code; the {} code takes {:.2} s), one thin SVD of J {:.2} s",
        peer["jacobian_eval_s"].as_f64().unwrap_or(f64::NAN),
        peer["jacobian"].as_str().unwrap_or("?"),
        peer["other_jacobian"].as_str().unwrap_or("?"),
        peer["other_jacobian_eval_s"].as_f64().unwrap_or(f64::NAN),
        peer["svd_s"].as_f64().unwrap_or(f64::NAN)
    );
    let relative = (cost_all - cost_scipy) / cost_scipy;
    println!(
        "final cost emgpipe vs scipy: {relative:+.3e} relative ({})",
        if relative <= 1e-6 {
            "agrees within 1e-6 or lower"
        } else {
            "HIGHER than scipy by more than 1e-6"
        }
    );
    println!(
        "case {name}: time ratio scipy / emgpipe: {:.1}x ({cores} threads), {:.1}x (1 thread)",
        time_scipy / time_all,
        time_scipy / time_one
    );
}
