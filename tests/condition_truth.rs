//! Conditioning the synthetic cohort recovers the generator's true excitations, and the
//! measured torque of Eq. 13 is the true quasi-static torque within encoder quantization.

mod common;
use common::*;

use emgpipe_model::Muscle;

#[test]
fn conditioned_envelopes_track_true_excitations() {
    let (_guard, cohort, out, stdout) = simulated_cohort(5, "run");
    assert_contains(&stdout, "condition 42,");

    let manifest = emgpipe_io::Manifest::from_path(&cohort.join("manifest.toml")).unwrap();
    let mut e_all = vec![Vec::new(); 6];
    let mut u_all = vec![Vec::new(); 6];
    let mut worst_torque = 0.0_f64;
    for trial in manifest.trials.iter().filter(|t| t.number.is_some()) {
        let c = read_one(&out.join(format!(
            "condition/conditioned/subject=S01/trial={}.parquet",
            trial.id
        )));
        let t = ground_truth(&cohort, "S01", &trial.id);
        let index = i64_column(&c, "sample_index");
        let truth_q = f64_column(&t, "knee_angle_rad");
        let q = f64_column(&c, "knee_angle_rad");
        let k = truth_rows(&index, &q, &truth_q);
        for m in Muscle::PAPER {
            let e = f64_column(&c, &format!("emg_{}", m.name()));
            let u = f64_column(&t, &format!("excitation_{}", m.name()));
            e_all[m.index()].extend(e);
            u_all[m.index()].extend(k.iter().map(|&j| u[j]));
        }
        let measured = f64_column(&c, "human_torque_nm");
        let truth = f64_column(&t, "quasi_static_torque_nm");
        for (row, &j) in k.iter().enumerate() {
            worst_torque = worst_torque.max((measured[row] - truth[j]).abs());
        }
    }
    // Spring (80 000 counts/rev at 200 N·m/rad) and knee (2^17 counts/rev) half-counts: < 0.0085 N·m.
    assert!(
        worst_torque < 0.0085,
        "Eq. 13 from conditioned data off by {worst_torque} N·m"
    );
    for m in Muscle::PAPER {
        let (e, u) = (&e_all[m.index()], &u_all[m.index()]);
        let n = e.len() as f64;
        let (me, mu) = (e.iter().sum::<f64>() / n, u.iter().sum::<f64>() / n);
        let cov: f64 = e.iter().zip(u).map(|(a, b)| (a - me) * (b - mu)).sum();
        let var_e: f64 = e.iter().map(|a| (a - me).powi(2)).sum();
        let var_u: f64 = u.iter().map(|b| (b - mu).powi(2)).sum();
        let correlation = cov / (var_e * var_u).sqrt();
        let slope =
            e.iter().zip(u).map(|(a, b)| a * b).sum::<f64>() / u.iter().map(|b| b * b).sum::<f64>();
        let rmse = (e.iter().zip(u).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n).sqrt();
        // Measured over seeds 5-8 (release build, same comparison): correlation 0.955-0.990, slope
        // 0.84-1.08 (semimembranosus lowest, an open finding), RMSE 0.004-0.035. The bounds sit just
        // outside that spread and still fail a chain that loses phase, scale or normalization (the
        // single-sample MVC peak gave slopes of 0.73-0.88 on seed 5, and no notch or a causal
        // envelope drops the correlation).
        println!("{m:?}: correlation {correlation:.4}, slope {slope:.3}, RMSE {rmse:.4}");
        assert!(correlation > 0.95, "{m:?}: correlation {correlation}");
        assert!((0.80..1.15).contains(&slope), "{m:?}: slope {slope}");
        assert!(rmse < 0.05, "{m:?}: RMSE {rmse}");
    }
}
