//! The replay's physical and numerical checks (issue 7): rest stays rest, the motor off is the
//! passive plant, the unforced damped plant never gains energy, halving the step changes little,
//! and the sit-to-stand assistance of the tele-impedance controller.

use emgpipe_replay::controller::{
    Controller, Off, TeleImpedance, TeleImpedanceSettings, TorqueAmplification, TorqueLoop,
    ZeroTorque,
};
use emgpipe_replay::integrate::rk4_step;
use emgpipe_replay::plant::{Gravity, SeaKnee, SeaKneeParameters};
use emgpipe_replay::profiles::{MinimumJerk, TrackingHuman};
use emgpipe_replay::replay::{replay, RecordedHuman};
use emgpipe_replay::study::RunSeries;

fn plant() -> SeaKnee {
    SeaKnee::new(SeaKneeParameters::default())
}

fn controllers() -> Vec<Box<dyn Controller>> {
    vec![
        Box::new(TeleImpedance::new(TeleImpedanceSettings::default()).unwrap()),
        Box::new(ZeroTorque::default()),
        Box::new(TorqueAmplification {
            gain: 0.5,
            torque_loop: TorqueLoop::default(),
        }),
        Box::new(Off),
    ]
}

fn silent(seconds: f64) -> RecordedHuman {
    let n = (seconds * 1000.0) as usize + 1;
    RecordedHuman {
        rate_hz: 1000.0,
        torque_nm: vec![0.0; n],
        stiffness_trend_index: vec![0.0; n],
    }
}

#[test]
fn zero_input_leaves_the_plant_at_rest() {
    // Standing straight (q = 0: no gravity torque), and seated on a level (gravity-free) leg.
    let mut level = plant();
    level.gravity = Gravity::Off;
    let seated = 90f64.to_radians();
    for (p, x0) in [(plant(), [0.0; 4]), (level, [seated, 0.0, seated, 0.0])] {
        for mut c in controllers() {
            let s = replay(&p, c.as_mut(), &mut silent(2.0), x0, 2.0, 1000.0, 1);
            let moved = s
                .knee_angle_rad
                .iter()
                .chain(&s.exo_angle_rad)
                .map(|q| (q - x0[0]).abs())
                .fold(0.0, f64::max);
            assert_eq!(moved, 0.0, "{:?}: the plant moved by {moved}", c.kind());
            assert!(
                s.motor_torque_nm.iter().all(|t| *t == 0.0),
                "{:?}",
                c.kind()
            );
        }
    }
}

#[test]
fn with_the_motor_off_the_replay_is_the_passive_plant() {
    let p = plant();
    let x0 = [1.2, 0.0, 1.2, 0.0];
    let torque: Vec<f64> = (0..=3000)
        .map(|k| -150.0 * (k as f64 * 0.002).sin())
        .collect();
    let mut human = RecordedHuman {
        rate_hz: 1000.0,
        torque_nm: torque.clone(),
        stiffness_trend_index: vec![0.5; torque.len()],
    };
    let s = replay(&p, &mut Off, &mut human, x0, 3.0, 1000.0, 1);
    // The same plant integrated directly with τ_e = 0.
    let mut x = x0;
    for (k, tau) in torque.iter().enumerate().take(3000) {
        assert_eq!(s.knee_angle_rad[k], x[0]);
        assert_eq!(s.exo_angle_rad[k], x[2]);
        x = rk4_step(&x, 1e-3, |y| p.derivative(y, *tau, 0.0));
    }
    assert_eq!(s.knee_angle_rad[3000], x[0]);
}

#[test]
fn the_unforced_damped_plant_never_gains_energy() {
    let mut seed = 11u64;
    let mut uniform = move |lo: f64, hi: f64| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((seed >> 11) as f64 / (1u64 << 53) as f64)
    };
    for gravity in [Gravity::Flexion, Gravity::AsPrinted, Gravity::Off] {
        let mut p = plant();
        p.gravity = gravity;
        for _ in 0..20 {
            let q = uniform(0.0, 2.0);
            let mut x = [
                q,
                uniform(-3.0, 3.0),
                q + uniform(-0.2, 0.2),
                uniform(-3.0, 3.0),
            ];
            let e0 = p.energy_j(&x);
            let mut e = e0;
            for _ in 0..5000 {
                x = rk4_step(&x, 1e-3, |y| p.derivative(y, 0.0, 0.0));
                let next = p.energy_j(&x);
                assert!(
                    next <= e + 1e-9 * e0.abs().max(1.0),
                    "{gravity:?}: energy rose from {e} to {next}"
                );
                e = next;
            }
            assert!(e < e0, "{gravity:?}: no dissipation ({e0} → {e})");
        }
    }
}

fn sit_to_stand(
    controller: &mut dyn Controller,
    substeps: usize,
) -> emgpipe_replay::replay::ReplaySeries {
    let p = plant();
    let seated = 90f64.to_radians();
    let mut human = TrackingHuman {
        plant: p,
        trajectory: MinimumJerk {
            from_rad: seated,
            to_rad: 5f64.to_radians(),
            start_s: 0.5,
            duration_s: 2.0,
        },
        stiffness_nm_per_rad: 300.0,
        damping_nm_s_per_rad: 30.0,
        sti_torque_scale_nm: 200.0,
        weight_transfer_s: 0.0,
    };
    replay(
        &p,
        controller,
        &mut human,
        [seated, 0.0, seated, 0.0],
        3.5,
        1000.0,
        substeps,
    )
}

#[test]
fn halving_the_step_changes_the_sit_to_stand_by_less_than_a_microradian() {
    let settings = TeleImpedanceSettings::default();
    let a = sit_to_stand(&mut TeleImpedance::new(settings).unwrap(), 1);
    let b = sit_to_stand(&mut TeleImpedance::new(settings).unwrap(), 2);
    let max_difference = |x: &[f64], y: &[f64]| {
        x.iter()
            .zip(y)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let dq = max_difference(&a.knee_angle_rad, &b.knee_angle_rad);
    let dtau = max_difference(&a.exo_torque_nm, &b.exo_torque_nm);
    println!("step halving: max |Δq| = {dq:.3e} rad, max |Δτ_s| = {dtau:.3e} N·m");
    assert!(dq < 1e-6, "{dq}");
    assert!(dtau < 1e-3, "{dtau}");
}

#[test]
fn tele_impedance_carries_part_of_the_sit_to_stand_torque() {
    let unassisted = RunSeries::from(sit_to_stand(&mut Off, 1)).summary();
    let transparent = RunSeries::from(sit_to_stand(&mut ZeroTorque::default(), 1)).summary();
    let assisted = sit_to_stand(
        &mut TeleImpedance::new(TeleImpedanceSettings::default()).unwrap(),
        1,
    );
    let s = RunSeries::from(assisted.clone()).summary();
    println!("off:            {unassisted:?}");
    println!("zero torque:    {transparent:?}");
    println!("tele-impedance: {s:?}");
    // The motion is completed in every case (the human tracks the trajectory).
    assert!(assisted.knee_angle_rad.last().unwrap().to_degrees() < 10.0);
    // Assistance lowers the human's peak and RMS torque against the passive exoskeleton.
    assert!(s.peak_human_torque_nm < unassisted.peak_human_torque_nm);
    assert!(s.rms_human_torque_nm < unassisted.rms_human_torque_nm);
    assert!(s.exo_impulse_share > 0.1, "{}", s.exo_impulse_share);
    assert!(
        transparent.exo_impulse_share < 0.02,
        "{}",
        transparent.exo_impulse_share
    );
}

#[test]
fn the_default_studies_run_in_parallel_reproducibly_and_give_the_paper_s_order_of_share() {
    use emgpipe_replay::controller::ControllerKind;
    use emgpipe_replay::study::{plan_and_run, Study};
    use emgpipe_replay::ReplayConfig;
    let config = ReplayConfig::default();
    let total = std::sync::atomic::AtomicUsize::new(0);
    let runs = plan_and_run(&config, &[], &|_, n| {
        total.store(n, std::sync::atomic::Ordering::Relaxed)
    })
    .unwrap();
    assert_eq!(runs.len(), total.into_inner(), "progress counts every run");
    // 3 K_max × 4 controllers + 2 VSwing models × (unassisted + OFAC).
    assert_eq!(runs.len(), 16);
    let again = plan_and_run(&config, &[], &|_, _| {}).unwrap();
    assert_eq!(runs, again, "same configuration, same runs");
    let find = |controller: ControllerKind, kmax: f64| {
        runs.iter()
            .find(|r| {
                r.study == Study::SitToStand
                    && r.controller == controller
                    && r.parameters.max_stiffness_nm_per_rad == Some(kmax)
            })
            .unwrap()
            .summary
    };
    // Paper 000 §8: "about 30 % of the user's torque". Per-knee load (30 kg: the exoskeleton is
    // on one of the two legs that stand up), K_max 60 N·m/rad, k_f 0.034, a = 1 N·m.
    for kmax in [30.0, 60.0, 120.0] {
        let s = find(ControllerKind::TeleImpedance, kmax);
        println!(
            "K_max {kmax}: impulse share {:.1} %, peak ratio {:.1} %, human RMS reduction {:.1} %",
            100.0 * s.exo_impulse_share,
            100.0 * s.exo_to_human_peak_ratio,
            100.0 * s.human_rms_reduction.unwrap()
        );
    }
    let s = find(ControllerKind::TeleImpedance, 60.0);
    assert!((0.2..0.4).contains(&s.exo_impulse_share), "{s:?}");
    assert!(s.human_rms_reduction.unwrap() > 0.1);
    // More stiffness range, more assistance (§8: "increasing the desired stiffness range").
    assert!(find(ControllerKind::TeleImpedance, 120.0).exo_impulse_share > s.exo_impulse_share);
    assert!(find(ControllerKind::TeleImpedance, 30.0).exo_impulse_share < s.exo_impulse_share);
    // Paper 000 §7 finds tele-impedance smoother than amplification. With a noise-free synthetic
    // τ̂_h that does not follow (amplification is then as smooth as τ_h itself): printed for
    // the notes, not asserted.
    let amplification = runs
        .iter()
        .find(|r| {
            r.study == Study::SitToStand
                && matches!(r.controller, ControllerKind::TorqueAmplification { .. })
        })
        .unwrap()
        .summary;
    println!(
        "amplification: share {:.1} %, torque rate RMS {:.0} N·m/s; tele-impedance {:.0} N·m/s",
        100.0 * amplification.exo_impulse_share,
        amplification.rms_exo_torque_rate_nm_per_s,
        s.rms_exo_torque_rate_nm_per_s
    );
    // VSwing runs carry their reduction against the detached actuator.
    let ofac: Vec<_> = runs
        .iter()
        .filter(|r| r.controller == ControllerKind::Ofac)
        .collect();
    assert_eq!(ofac.len(), 2);
    assert!(ofac
        .iter()
        .all(|r| r.summary.human_rms_reduction.unwrap() > 0.05));
}
