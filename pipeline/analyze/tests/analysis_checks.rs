//! The analysis against independent references: time-domain replays of the same loops, the
//! replay's own Eq. 5, Monte-Carlo samples of Δ, and the general μ bounds.

use emgpipe_analyze::mu::{
    lower_bound_search, upper_bound_d_scaling, Copies, Field, Structure, UncertaintyReading, C64,
};
use emgpipe_analyze::ofac::{evaluate, uncertain_pair, OfacDesign};
use emgpipe_analyze::teleimpedance::DampingSign;
use emgpipe_analyze::TeleImpedanceAnalysis;
use emgpipe_replay::ofac::{replay_vswing, Harmonic, Ofac, VSwingModel, VelocitySource};
use emgpipe_replay::plant::{Gravity, SeaKnee, SeaKneeParameters};
use emgpipe_replay::vswing::{VSwing, VSwingParameters};

/// The amplitude of the ω-component of `x` over its last `periods` whole periods (a DFT bin).
fn amplitude(x: &[f64], dt: f64, omega: f64, periods: f64) -> f64 {
    let n = (periods * std::f64::consts::TAU / omega / dt).round() as usize;
    let start = x.len() - n;
    let (mut c, mut s) = (0.0, 0.0);
    for (k, v) in x[start..].iter().enumerate() {
        let t = (start + k) as f64 * dt;
        c += v * (omega * t).cos();
        s += v * (omega * t).sin();
    }
    2.0 * (c * c + s * s).sqrt() / n as f64
}

#[test]
fn a_steady_sine_in_the_time_domain_has_the_amplitude_of_x_h_over_tau_h() {
    let plant = SeaKnee {
        parameters: SeaKneeParameters::default(),
        gravity: Gravity::Off,
    };
    // §5/§6.2's loop: b = 0.01 s, k_f = 0.034, K_c at the link, Eq. 23 re-derived.
    let analysis = TeleImpedanceAnalysis::default().loop_for(Gravity::Off, DampingSign::Eq32);
    assert_eq!(analysis.plant, plant.parameters);
    let (k_c, b, k_f) = (30.0, analysis.damping_ratio_s, analysis.sensitivity);
    for omega in [1.0, 6.0, 15.0] {
        let dt = 2e-4;
        let steps = (80.0 / dt) as usize;
        // [q, q̇, θ_e, θ̇_e, θ_eq]; θ_eq = ∫k_f·sin(ωt) started at its zero-mean phase.
        let mut x = [0.0, 0.0, 0.0, 0.0, -k_f / omega];
        let mut q = Vec::with_capacity(steps);
        for k in 0..steps {
            let t0 = k as f64 * dt;
            // τ_h(t) is piecewise smooth over the step: RK4 evaluates it at its stage times.
            let f = |s: &[f64; 5], t: f64| {
                let tau_h = (omega * t).sin();
                let tau_e = k_c * (s[4] - s[2]) + b * k_c * (k_f * tau_h - s[3]);
                let d = plant.derivative(&[s[0], s[1], s[2], s[3]], tau_h, tau_e);
                [d[0], d[1], d[2], d[3], k_f * tau_h]
            };
            // A time-dependent RK4 written out (the model crate's rk4_step is autonomous).
            let add = |a: &[f64; 5], b: &[f64; 5], h: f64| -> [f64; 5] {
                std::array::from_fn(|i| a[i] + h * b[i])
            };
            let k1 = f(&x, t0);
            let k2 = f(&add(&x, &k1, 0.5 * dt), t0 + 0.5 * dt);
            let k3 = f(&add(&x, &k2, 0.5 * dt), t0 + 0.5 * dt);
            let k4 = f(&add(&x, &k3, dt), t0 + dt);
            x = std::array::from_fn(|i| {
                x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
            q.push(x[0]);
        }
        // q[k] is at t = (k + 1)·dt.
        let mut shifted = vec![0.0];
        shifted.extend_from_slice(&q);
        // The last ~30 s, in whole periods.
        let periods = (30.0 * omega / std::f64::consts::TAU).floor();
        let measured = amplitude(&shifted, dt, omega, periods);
        let expected = analysis
            .knee_over_human_torque(k_c)
            .at_frequency(omega)
            .norm();
        assert!(
            (measured / expected - 1.0).abs() < 1e-3,
            "ω = {omega}: time domain {measured}, |H(jω)| {expected}"
        );
    }
}

#[test]
fn the_replays_vswing_torques_have_the_ratio_of_the_admittances() {
    let vswing = VSwing::new(VSwingParameters::default());
    let linear = vswing.linearized();
    let (alpha, beta) = (1.078, 0.024);
    let ofac = Ofac::default()
        .with_alpha(alpha)
        .unwrap()
        .with_beta(beta)
        .unwrap()
        .with_velocity(VelocitySource::Exact);
    for omega in [2.0, 8.0, 15.0] {
        let trajectory = Harmonic {
            mean_deg: 0.0,
            amplitude_deg: 5.0,
            angular_frequency_rad_per_s: omega,
        };
        let rate = 2000.0;
        let series = replay_vswing(
            &vswing,
            VSwingModel::Linear,
            Some(&ofac),
            &trajectory,
            20.0 * trajectory.period_s(),
            rate,
        );
        let dt = 1.0 / rate;
        let assisted = amplitude(&series.human_torque_nm, dt, omega, 10.0);
        let unassisted = amplitude(&series.unassisted_torque_nm, dt, omega, 10.0);
        // τ_h^a/τ_h^u = Yᵘ/Yᵃ (Eq. 10): 1/(1 + PA).
        let pa = emgpipe_analyze::ofac::point_assistance(&linear, alpha, beta, omega);
        assert!(
            ((unassisted / assisted) / (1.0 + pa) - 1.0).abs() < 1e-3,
            "ω = {omega}: replay {} against 1 + PA = {}",
            unassisted / assisted,
            1.0 + pa
        );
    }
}

#[test]
fn the_papers_gains_give_the_replays_mean_assistance() {
    // The design evaluates Eq. 5 with the replay's own routine (Simpson on 2000 intervals); here
    // it is checked against the mean of max(PA, 0) from this crate's Eq. 6, by the trapezoid
    // rule on 200 000 intervals — a different rule on a different code path.
    let linear = VSwing::new(VSwingParameters::default()).linearized();
    let point = evaluate(&linear, &OfacDesign::default(), 1.078, 0.024);
    let n = 200_000;
    let h = 20.0 / n as f64;
    let pa = |w: f64| emgpipe_analyze::ofac::point_assistance(&linear, 1.078, 0.024, w).max(0.0);
    let trapezoid =
        h * (0.5 * pa(0.0) + (1..n).map(|k| pa(k as f64 * h)).sum::<f64>() + 0.5 * pa(20.0)) / 20.0;
    assert!(
        (point.mean_assistance - trapezoid).abs() < 1e-6,
        "{point:?} vs {trapezoid}"
    );
    assert!((point.mean_assistance - 0.420).abs() < 5e-4);
}

fn structure(reading: UncertaintyReading) -> Structure {
    let groups: Vec<Vec<usize>> = match reading.copies {
        Copies::Repeated => vec![vec![0, 3], vec![1, 4], vec![2, 5], vec![6]],
        Copies::Independent => (0..7).map(|i| vec![i]).collect(),
    };
    let mut field = vec![reading.field; groups.len() - 1];
    field.push(Field::Complex); // Δ_f is a complex scalar
    Structure { groups, field }
}

/// F_u(Mᵒ, Δ_h) for a given δ against the perturbed Eq. 11 ratio built directly from Eq. 33.
#[test]
fn the_overall_matrix_of_eq_12_closes_to_the_perturbed_performance_ratio() {
    let linear = VSwing::new(VSwingParameters::default()).linearized();
    let design = OfacDesign::default();
    let (alpha, beta) = (1.078, 0.024);
    for omega in [0.5, 5.0, 30.0] {
        let s = C64::new(0.0, omega);
        let pair = uncertain_pair(&linear, &design, alpha, beta, omega);
        let p = design.uncertainty_weight.at(s);
        let mo = pair.overall_matrix([linear.inertia, linear.damping, linear.stiffness], p, s);
        for (d1, d2) in [
            ([0.3, -0.7, 0.5], [0.3, -0.7, 0.5]),
            ([0.9, 0.1, -0.4], [-0.2, 0.6, 0.8]),
        ] {
            let delta: Vec<f64> = d1.iter().chain(d2.iter()).copied().collect();
            // F_u = M22 + M21 Δ (I − M11 Δ)⁻¹ M12
            let m11 = mo.view((0, 0), (6, 6)).into_owned();
            let m12 = mo.view((0, 6), (6, 1)).into_owned();
            let m21 = mo.view((6, 0), (1, 6)).into_owned();
            let dmat = nalgebra::DMatrix::from_fn(6, 6, |i, j| {
                if i == j {
                    C64::new(delta[i], 0.0)
                } else {
                    C64::new(0.0, 0.0)
                }
            });
            let inner = (nalgebra::DMatrix::identity(6, 6) - &m11 * &dmat)
                .try_inverse()
                .unwrap();
            let fu = mo[(6, 6)] + (m21 * &dmat * inner * m12)[(0, 0)];
            let z = |d: &[f64; 3]| -> C64 { (0..3).map(|i| pair.q[i] * d[i]).sum() };
            let direct =
                pair.performance_weight * (pair.assisted + z(&d2)) / (pair.unassisted + z(&d1));
            assert!(
                (fu - direct).norm() < 1e-10 * direct.norm(),
                "ω {omega}: {fu} vs {direct}"
            );
        }
    }
}

#[test]
fn exact_mu_lies_between_the_general_bounds_and_above_every_sample() {
    let linear = VSwing::new(VSwingParameters::default()).linearized();
    let design = OfacDesign::default();
    // A point with μ near 1, where the bounds are informative.
    let (alpha, beta) = (1.1, 0.03);
    let mut state = 12345u64;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for omega in [1.0, 8.0, 25.0] {
        let s = C64::new(0.0, omega);
        let pair = uncertain_pair(&linear, &design, alpha, beta, omega);
        let p = design.uncertainty_weight.at(s);
        let mo = pair.overall_matrix([linear.inertia, linear.damping, linear.stiffness], p, s);
        for reading in UncertaintyReading::all() {
            let exact = pair.robust_performance(reading);
            let st = structure(reading);
            let upper = upper_bound_d_scaling(&mo, &st);
            let lower = lower_bound_search(&mo, &st, 4);
            assert!(
                lower <= exact * (1.0 + 1e-6) && exact <= upper * (1.0 + 1e-6),
                "ω {omega} {}: lower {lower} exact {exact} upper {upper}",
                reading.name()
            );
            // Random Δ in the unit ball: each singular det(I − MᵒΔ/k) gives μ ≥ 1/k; equivalently
            // k·|F(kδ)| < 1 for every k < 1/μ. Sample δ and check F at k = 0.999/μ.
            let k = 0.999 / exact;
            for _ in 0..200 {
                let mut d = [0.0; 6];
                let mut dc = [C64::new(0.0, 0.0); 6];
                for i in 0..6 {
                    d[i] = 2.0 * uniform() - 1.0;
                    dc[i] = match reading.field {
                        Field::Real => C64::new(d[i], 0.0),
                        Field::Complex => {
                            C64::from_polar(uniform().sqrt(), std::f64::consts::TAU * uniform())
                        }
                    };
                }
                if reading.copies == Copies::Repeated {
                    for i in 0..3 {
                        dc[i + 3] = dc[i];
                    }
                }
                let z1: C64 = (0..3).map(|i| pair.q[i] * dc[i] * k).sum();
                let z2: C64 = (0..3).map(|i| pair.q[i] * dc[i + 3] * k).sum();
                let f = pair.performance_weight * (pair.assisted + z2) / (pair.unassisted + z1);
                assert!(
                    k * f.norm() < 1.0 + 1e-9,
                    "ω {omega} {}: a sample beats μ",
                    reading.name()
                );
            }
        }
        // Robust stability: rank one, exact against the bounds on M₁₁ᵃ itself.
        let m11a = {
            let u = [s * s, s * linear.damping, C64::new(linear.stiffness, 0.0)];
            let w = [-(p * linear.inertia), -p, -p];
            nalgebra::DMatrix::from_fn(3, 3, |i, j| u[i] * w[j] / pair.assisted)
        };
        for field in [Field::Real, Field::Complex] {
            let exact = pair.robust_stability(field);
            let st = Structure {
                groups: (0..3).map(|i| vec![i]).collect(),
                field: vec![field; 3],
            };
            let upper = upper_bound_d_scaling(&m11a, &st);
            let lower = lower_bound_search(&m11a, &st, 4);
            assert!(
                lower <= exact * (1.0 + 1e-6) && exact <= upper * (1.0 + 1e-6),
                "RS ω {omega} {field:?}: {lower} ≤ {exact} ≤ {upper}"
            );
        }
    }
}

/// The exact μ_RP against a dense search of the perturbation set's boundary (real δ: the cube's
/// edges, 4000 points each; complex δ: the torus of phases), over the whole μ grid: just inside
/// 1/μ no δ makes k·|F| reach 1, just outside one does. (A dense sampling is a lower bound of
/// the maximum, so the second check has 1 % of slack.)
#[test]
fn exact_mu_is_attained_and_never_beaten_across_frequency() {
    let linear = VSwing::new(VSwingParameters::default()).linearized();
    let design = OfacDesign::default();
    for (alpha, beta) in [(1.17, 0.034), (1.0837, 0.0241)] {
        for omega in emgpipe_analyze::poly::log_grid(0.01, 1000.0, 60) {
            let pair = uncertain_pair(&linear, &design, alpha, beta, omega);
            let reading = UncertaintyReading {
                field: Field::Real,
                copies: Copies::Repeated,
            };
            let mu = pair.robust_performance(reading);
            let sampled = |k: f64| {
                let mut best: f64 = 0.0;
                let n = 4000;
                for free in 0..3 {
                    let others: Vec<usize> = (0..3).filter(|&m| m != free).collect();
                    for s1 in [-1.0, 1.0] {
                        for s2 in [-1.0, 1.0] {
                            for t in 0..=n {
                                let mut d = [0.0; 3];
                                d[free] = -1.0 + 2.0 * t as f64 / n as f64;
                                d[others[0]] = s1;
                                d[others[1]] = s2;
                                let z: C64 = (0..3).map(|m| pair.q[m] * d[m] * k).sum();
                                let f = pair.performance_weight * (pair.assisted + z)
                                    / (pair.unassisted + z);
                                best = best.max(k * f.norm());
                            }
                        }
                    }
                }
                best
            };
            let mu_a = pair.unassisted_robust_stability(Field::Real);
            assert!(
                sampled(0.999 / mu) < 1.0,
                "α {alpha} β {beta} ω {omega}: a sample beats μ = {mu}"
            );
            // Where μ is the performance part (not the unassisted loop's own μ), it is reached.
            if mu > mu_a * 1.02 {
                assert!(
                    sampled(1.01 / mu) >= 1.0,
                    "α {alpha} β {beta} ω {omega}: μ = {mu} is not attained"
                );
            }
        }
    }
}
