//! The generator's ground truth is the model's own output, and what the simulated sensors
//! record reproduces the torque of paper 000 Eq. 13 within the sensors' quantization.

mod common;
use common::*;

use emgpipe_model::{
    model_with_parameters, ModelOptions, Muscle, MuscleParameters, ParameterSet, PARAMETER_NAMES,
};

#[test]
fn truth_equals_the_model_and_sensors_measure_eq13_within_quantization() {
    let (_guard, cohort, out, _) = simulated_cohort(99, "ingest");

    // Rebuild the subject's true model from the parameters table alone.
    let params = read_one(&cohort.join("ground_truth/parameters.parquet"));
    let (muscles, names, values) = (
        str_column(&params, "muscle"),
        str_column(&params, "parameter"),
        f64_column(&params, "true_value"),
    );
    let nominal = ParameterSet::gait2392();
    let true_parameters: [MuscleParameters; 6] = Muscle::PAPER.map(|m| {
        MuscleParameters::from_array(std::array::from_fn(|k| {
            let row = (0..muscles.len())
                .find(|&r| muscles[r] == m.name() && names[r] == PARAMETER_NAMES[k])
                .unwrap();
            values[row]
        }))
    });
    let deviations = f64_column(&params, "relative_deviation");
    assert!(
        deviations
            .iter()
            .filter(|d| d.is_finite())
            .all(|d| d.abs() <= 0.08 + 1e-12),
        "draws exceed ±8 %"
    );
    let model = model_with_parameters(
        &true_parameters,
        &nominal.paper_tendon_slack_lengths_m().unwrap(),
        ModelOptions::default(),
    );

    let subjects = read_one(&cohort.join("ground_truth/subjects.parquet"));
    let gravity_moment = (f64_column(&subjects, "shank_mass_kg")[0]
        + f64_column(&subjects, "exo_lower_segment_mass_kg")[0])
        * 9.81
        * f64_column(&subjects, "com_distance_m")[0];
    let manifest = emgpipe_io::Manifest::from_path(&cohort.join("manifest.toml")).unwrap();
    let k_s = manifest.sensors.series_stiffness_nm_per_rad.unwrap();
    let spring_step =
        std::f64::consts::TAU / manifest.sensors.spring_encoder_counts_per_rev.unwrap() as f64;
    let knee_step =
        std::f64::consts::TAU / manifest.sensors.knee_encoder_counts_per_rev.unwrap() as f64;
    // Quantization bound of Eq. 13 from the two encoders (half a count each).
    let bound = k_s * spring_step / 2.0 + gravity_moment * knee_step / 2.0 + 1e-9;

    let mut checked = 0;
    for trial in manifest
        .trials
        .iter()
        .filter(|t| !t.task.starts_with("mvc"))
    {
        let truth = ground_truth(&cohort, &trial.subject, &trial.id);
        let q = f64_column(&truth, "knee_angle_rad");
        let qd = f64_column(&truth, "knee_velocity_rad_per_s");
        let model_torque = f64_column(&truth, "model_torque_nm");
        let human = f64_column(&truth, "human_torque_nm");
        let quasi_static = f64_column(&truth, "quasi_static_torque_nm");
        let u = muscle_columns(&truth, "excitation_");
        for k in (0..q.len()).step_by(7) {
            let excitations: [f64; 6] = std::array::from_fn(|i| u[i][k]);
            let state = model.evaluate(&excitations, q[k], qd[k]);
            assert!(
                (state.torque_nm - model_torque[k]).abs() < 1e-9,
                "{}: model torque differs at {k}",
                trial.id
            );
            // Static optimization delivers the Eq. 12 torque the motion requires.
            assert!(
                (model_torque[k] - human[k]).abs() < 1e-6,
                "{}: {} vs {} at {k}",
                trial.id,
                model_torque[k],
                human[k]
            );
        }

        // Eq. 13 from the ingested encoder samples.
        let enc = read_one(&out.join("ingest").join(format!(
            "raw_encoder/subject={}/trial={}.parquet",
            trial.subject, trial.id
        )));
        let index = i64_column(&enc, "sample_index");
        let knee = f64_column(&enc, "knee_angle_rad");
        let spring = f64_column(&enc, "spring_deflection_rad");
        let vertical = trial.shank_vertical_knee_angle_deg.unwrap().to_radians();
        let rows = truth_rows(&index, &knee, &q);
        let mut worst = 0.0_f64;
        for (i, &k) in rows.iter().enumerate() {
            let measured = k_s * spring[i] + gravity_moment * (knee[i] - vertical).sin();
            worst = worst.max((measured - quasi_static[k]).abs());
        }
        assert!(
            worst <= bound,
            "{}: Eq. 13 from sensors off by {worst} N·m (bound {bound})",
            trial.id
        );
        checked += 1;
    }
    assert_eq!(checked, 40);
}
