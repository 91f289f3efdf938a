//! Paper 001 on the VSwing motion: the linear model against Eq. 29–30 and Eq. 5, the nonlinear
//! model against the linear one at small amplitude, and OFAC lowering the required torque.
//!
//! Independent reference for Eq. 5 (numpy 2.x, trapezoid on 200 001 points), run as:
//!
//! ```text
//! python3 -c "import numpy as np
//! L1,L2=0.441,0.443; I2,m2,Lc2,m3,B2=0.399,6.65,0.178,1.45,1.55; g=9.81; r=L1/(L1+L2)
//! M=(I2+m2*Lc2**2-m2*L2*Lc2)*r; G=(m2*Lc2+m3*L2)*g*r; V=B2
//! th=-(0.3*0.05+0.25*0.05)/0.55; Kp=th**2*8600; Bp=th**2*2.56; al,be=1.078,0.024
//! Ma=M-be*Bp; Va=V-be*Kp-(al-1)*Bp; Ga=G-(al-1)*Kp; w=np.linspace(0,20,200001)
//! Yu=1/np.abs(G-M*w**2+1j*V*w); Ya=1/np.abs(Ga-Ma*w**2+1j*Va*w)
//! print(M, G, np.trapezoid(np.maximum((Ya-Yu)/Yu,0),w)/20)"
//! 0.04256323472850678 8.93651105260181 0.42030432564978515
//! ```

use emgpipe_replay::ofac::{replay_vswing, Harmonic, Ofac, VSwingModel, VelocitySource};
use emgpipe_replay::vswing::{is_stable, VSwing, VSwingParameters};

fn plant() -> VSwing {
    VSwing::new(VSwingParameters::default())
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn peak(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[test]
fn the_paper_s_ofac_gains_give_its_mean_assistance_ratio() {
    let lin = plant().linearized();
    let a = lin.mean_assistance_ratio(1.078, 0.024, 20.0, 200_000);
    println!("A(20 rad/s) = {a:.6} (paper 001 §7.1: 0.43)");
    // Against the numpy figure (module docs); the max(·, 0) kink limits both rules to ~1e-7.
    assert!((a - 0.420_304_325_649_785).abs() < 1e-6, "{a}");
    // The published 0.43 is for the unrounded optimum; the printed α, β are rounded to 1e-3.
    assert!((a - 0.43).abs() < 0.015);
    assert!(is_stable(lin.assisted(1.078, 0.024)));
    // Reading B_s as N·m·s/rad instead (B_s′ = 2.56) makes the assisted inertia negative.
    let mut other = lin;
    other.spring_damping_nm_s_per_rad = 2.56;
    assert!(other.assisted(1.078, 0.024).0 < 0.0);
    assert!(!is_stable(other.assisted(1.078, 0.024)));
}

#[test]
fn the_linear_replay_is_the_apparent_system_of_eq_29_30() {
    // With the exact stroke rate, Eq. 26 with Eq. 28 substituted must be M_a·θ̈ + V_a·θ̇ + G_a·θ.
    let p = plant();
    let trajectory = Harmonic::default();
    let ofac = Ofac::default().with_velocity(VelocitySource::Exact);
    let s = replay_vswing(
        &p,
        VSwingModel::Linear,
        Some(&ofac),
        &trajectory,
        3.0,
        1000.0,
    );
    let (m, v, g) = p.linearized().assisted(1.078, 0.024);
    let (mu, vu, gu) = p.linearized().unassisted();
    let mut worst = 0.0f64;
    for (k, t) in s.time_s.iter().enumerate() {
        let [q, qd, qdd] = trajectory.at(*t);
        worst = worst.max((s.human_torque_nm[k] - (m * qdd + v * qd + g * q)).abs());
        worst = worst.max((s.unassisted_torque_nm[k] - (mu * qdd + vu * qd + gu * q)).abs());
    }
    assert!(worst < 1e-12, "{worst}");
}

#[test]
fn ofac_with_unit_gain_and_no_rate_term_carries_nothing() {
    // α = 1, β = 0: the motor follows the stroke, the spring never deflects.
    for model in [VSwingModel::Linear, VSwingModel::Nonlinear] {
        let ofac = Ofac::default()
            .with_alpha(1.0)
            .unwrap()
            .with_beta(0.0)
            .unwrap()
            .with_velocity(VelocitySource::Exact);
        let s = replay_vswing(
            &plant(),
            model,
            Some(&ofac),
            &Harmonic::default(),
            2.0,
            1000.0,
        );
        assert!(peak(&s.exo_torque_nm) < 1e-12, "{model:?}");
        assert_eq!(s.human_torque_nm, s.unassisted_torque_nm);
    }
}

#[test]
fn the_nonlinear_model_agrees_with_the_linearization_at_small_amplitude() {
    // About standing (mean 0), the relative difference must vanish like the amplitude squared.
    let p = plant();
    let ofac = Ofac::default().with_velocity(VelocitySource::Exact);
    let difference = |amplitude_deg: f64, controller: Option<&Ofac>| {
        let h = Harmonic {
            mean_deg: 0.0,
            amplitude_deg,
            angular_frequency_rad_per_s: 5.0,
        };
        let lin = replay_vswing(&p, VSwingModel::Linear, controller, &h, 2.5, 1000.0);
        let non = replay_vswing(&p, VSwingModel::Nonlinear, controller, &h, 2.5, 1000.0);
        let d: Vec<f64> = lin
            .human_torque_nm
            .iter()
            .zip(&non.human_torque_nm)
            .map(|(a, b)| a - b)
            .collect();
        rms(&d) / rms(&lin.human_torque_nm)
    };
    // Without the actuator the model is symmetric about standing (a pendulum: sin, cos and
    // centripetal terms), so the first correction is cubic: second order in relative terms.
    let (d1, d2, d4) = (
        difference(1.0, None),
        difference(2.0, None),
        difference(4.0, None),
    );
    println!("unassisted, relative RMS difference at 1°/2°/4°: {d1:.2e} {d2:.2e} {d4:.2e}");
    assert!(d1 < 2e-4, "{d1}");
    for ratio in [d2 / d1, d4 / d2] {
        assert!((3.5..4.5).contains(&ratio), "not second order: {ratio}");
    }
    // The actuator's length is not symmetric in θ_h (its sin θ_h term): L_a″(0) = −0.136 m/rad²
    // against ϑ = −0.05 m/rad, so its lever changes by 2.7·θ_h relative, a first-order effect.
    let (d1, d2, d4) = (
        difference(1.0, Some(&ofac)),
        difference(2.0, Some(&ofac)),
        difference(4.0, Some(&ofac)),
    );
    println!("with OFAC, relative RMS difference at 1°/2°/4°: {d1:.2e} {d2:.2e} {d4:.2e}");
    assert!(d1 < 0.03, "{d1}");
    for ratio in [d2 / d1, d4 / d2] {
        assert!((1.8..2.2).contains(&ratio), "not first order: {ratio}");
    }
    let (_, _, curvature) = p.actuator_length(0.0);
    assert!((curvature + 0.136).abs() < 1e-3, "{curvature}");
}

#[test]
fn ofac_lowers_the_required_knee_torque_on_the_vswing_harmonic() {
    // Paper 001 §7.1/§7.3: α = 1.078, β = 0.024, the 20°/5 rad/s harmonic (0–40°), velocity from
    // the high-gain observer (γ = 10, ε = 0.005), 5 periods at 1 kHz.
    let p = plant();
    let h = Harmonic::default();
    let duration = 5.0 * h.period_s();
    let ofac = Ofac::default();
    for model in [VSwingModel::Linear, VSwingModel::Nonlinear] {
        let s = replay_vswing(&p, model, Some(&ofac), &h, duration, 1000.0);
        let exact = replay_vswing(
            &p,
            model,
            Some(&Ofac::default().with_velocity(VelocitySource::Exact)),
            &h,
            duration,
            1000.0,
        );
        let (rms_a, rms_u) = (rms(&s.human_torque_nm), rms(&s.unassisted_torque_nm));
        let (peak_a, peak_u) = (peak(&s.human_torque_nm), peak(&s.unassisted_torque_nm));
        let rms_reduction = 1.0 - rms_a / rms_u;
        let peak_reduction = 1.0 - peak_a / peak_u;
        println!(
            "{model:?}: RMS {rms_u:.3} → {rms_a:.3} N·m ({:.1} %), peak {peak_u:.3} → {peak_a:.3} N·m ({:.1} %); exact velocity RMS {:.3}",
            100.0 * rms_reduction,
            100.0 * peak_reduction,
            rms(&exact.human_torque_nm)
        );
        assert!(rms_reduction > 0.05, "{model:?}: {rms_reduction}");
        assert!(peak_reduction > 0.05, "{model:?}: {peak_reduction}");
        // The observer (its lag, and its low end-of-period estimate at 1 kHz, see
        // `observer.rs`) only touches the β term: measured 0.44 % (linear) and 4.3 % (nonlinear)
        // of the RMS; the bound is a sanity check that it stays a correction.
        let observer_cost = (rms_a - rms(&exact.human_torque_nm)).abs() / rms_a;
        println!(
            "{model:?}: observer vs exact rate: {:.2} % of the RMS",
            100.0 * observer_cost
        );
        assert!(observer_cost < 0.1, "{observer_cost}");
    }
    // The linear model's reduction follows from Eq. 29–31 in closed form: the mean part scales
    // with G_a/G_u, the harmonic with |Z_a(jω)|/|Z_u(jω)|.
    let lin = p.linearized();
    let (ma, va, ga) = lin.assisted(1.078, 0.024);
    let (mu, vu, gu) = lin.unassisted();
    let w: f64 = 5.0;
    let a = 20f64.to_radians();
    let mean_square = |m: f64, v: f64, g: f64| {
        let z = (g - m * w * w).hypot(v * w);
        (g * a).powi(2) + 0.5 * (z * a).powi(2)
    };
    let predicted = 1.0 - (mean_square(ma, va, ga) / mean_square(mu, vu, gu)).sqrt();
    let s = replay_vswing(
        &p,
        VSwingModel::Linear,
        Some(&Ofac::default().with_velocity(VelocitySource::Exact)),
        &h,
        duration,
        1000.0,
    );
    // Five whole periods sampled at 1 kHz, both ends included: the RMS matches the continuous
    // mean square to about one sample in 6283.
    let simulated = 1.0 - rms(&s.human_torque_nm) / rms(&s.unassisted_torque_nm);
    println!("linear reduction: simulated {simulated:.5}, Eq. 29–31 {predicted:.5}");
    assert!(
        (simulated - predicted).abs() < 1e-3,
        "{simulated} vs {predicted}"
    );
}

#[test]
fn bad_observer_gains_in_the_study_config_are_refused() {
    let mut config = emgpipe_replay::ReplayConfig::default();
    config.vswing.observer_epsilon = -1.0;
    let error = emgpipe_replay::plan_and_run(&config, &[], &|_, _| {}).unwrap_err();
    assert!(error.contains("ε must be positive"), "{error}");
}
