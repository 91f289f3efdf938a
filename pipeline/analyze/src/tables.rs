//! The analysis tables (schemas in `schemas/analysis_*.json`).

use arrow_array::RecordBatch;
use emgpipe_io::{field_columns, IoError, TableBuilder};
use emgpipe_replay::plant::Gravity;

use crate::ofac::DesignPoint;
use crate::teleimpedance::{DampingSign, GainSide};
use crate::{DesignRow, MuRow, PeakRow, PoleRow, Published, ResponseRow, StabilityRow};

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The gravity reading's name in the tables.
pub fn gravity_name(g: Gravity) -> &'static str {
    match g {
        Gravity::AsPrinted => "as_printed",
        Gravity::Flexion => "flexion",
        Gravity::Off => "off",
    }
}

/// The damping-sign reading's name in the tables.
pub fn damping_name(d: DampingSign) -> &'static str {
    match d {
        DampingSign::Eq32 => "eq32",
        DampingSign::Eq36AsPrinted => "eq36_as_printed",
    }
}

/// The gain side's name in the tables.
pub fn gain_side_name(g: GainSide) -> &'static str {
    match g {
        GainSide::Link => "link",
        GainSide::Motor => "motor",
    }
}

/// The `analysis_frequency_response` table.
pub fn responses(rows: &[ResponseRow]) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("analysis_frequency_response")
        .utf8("study", rows.iter().map(|r| r.study))
        .utf8("transfer", rows.iter().map(|r| r.transfer))
        .opt_utf8("case", rows.iter().map(|r| r.case.as_deref()));
    field_columns!(b, rows, |r| r;
        opt_f64: active_stiffness_nm_per_rad, series_stiffness_nm_per_rad, alpha, beta_s;
        f64: omega_rad_per_s, magnitude_db, phase_deg)
    .finish()
}

/// The `analysis_peaks` table.
pub fn peaks(rows: &[PeakRow]) -> Result<RecordBatch, IoError> {
    field_columns!(TableBuilder::new("analysis_peaks"), rows, |r| r;
        f64: active_stiffness_nm_per_rad, peak_omega_rad_per_s, peak_db)
    .finish()
}

/// The `analysis_poles` table.
pub fn poles(rows: &[PoleRow]) -> Result<RecordBatch, IoError> {
    field_columns!(TableBuilder::new("analysis_poles"), rows, |r| r;
        f64: active_stiffness_nm_per_rad, series_stiffness_nm_per_rad, real, imag;
        bool: dominant;
        f64: natural_frequency_rad_per_s, damping_ratio)
    .finish()
}

/// The `analysis_stability` table.
pub fn stability(rows: &[StabilityRow]) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("analysis_stability")
        .utf8("gravity", rows.iter().map(|r| gravity_name(r.gravity)))
        .utf8(
            "damping_sign",
            rows.iter().map(|r| damping_name(r.damping_sign)),
        )
        .utf8(
            "gain_side",
            rows.iter().map(|r| gain_side_name(r.gain_side)),
        );
    let b = field_columns!(b, rows, |r| r;
        f64: min_stiffness_nm_per_rad, max_stiffness_nm_per_rad);
    field_columns!(b, rows, |r| r.result; bool: feasible)
        .opt_f64(
            "condition_bound",
            rows.iter()
                .map(|r| finite(r.result.condition_bound))
                .collect(),
        )
        .bool(
            "infeasibility_certificate",
            rows.iter()
                .map(|r| r.result.infeasibility_certificate)
                .collect(),
        )
        .utf8(
            "solver_status",
            rows.iter().map(|r| r.result.solver_status.as_str()),
        )
        .opt_f64(
            "min_eigenvalue_p",
            rows.iter()
                .map(|r| finite(r.result.min_eigenvalue_p))
                .collect(),
        )
        .opt_f64(
            "min_eigenvalue_lyapunov",
            rows.iter()
                .map(|r| finite(r.result.min_eigenvalue_lyapunov))
                .collect(),
        )
        .f64(
            "max_vertex_real_part",
            rows.iter().map(|r| r.result.max_vertex_real_part).collect(),
        )
        .opt_f64(
            "largest_stable_max_nm_per_rad",
            rows.iter()
                .map(|r| r.largest_stable_max_nm_per_rad)
                .collect(),
        )
        .f64(
            "search_limit_nm_per_rad",
            rows.iter().map(|r| r.search_limit_nm_per_rad).collect(),
        )
        .f64(
            "switching_spectral_radius",
            rows.iter().map(|r| r.switching.0).collect(),
        )
        .f64(
            "switching_dwell_min_s",
            rows.iter().map(|r| r.switching.1).collect(),
        )
        .f64(
            "switching_dwell_max_s",
            rows.iter().map(|r| r.switching.2).collect(),
        )
        .finish()
}

/// The `analysis_mu` table.
pub fn mu(rows: &[MuRow]) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("analysis_mu")
        .utf8("case", rows.iter().map(|r| r.case.as_str()))
        .utf8("reading", rows.iter().map(|r| r.reading.name()));
    field_columns!(b, rows, |r| r; f64: alpha, beta_s, omega_rad_per_s)
        .f64(
            "mu_robust_stability",
            rows.iter().map(|r| r.robust_stability).collect(),
        )
        .f64(
            "mu_robust_performance",
            rows.iter().map(|r| r.robust_performance).collect(),
        )
        .finish()
}

/// The `analysis_design_map` table: every grid point of every design.
pub fn design_map(
    rows: &[(String, crate::mu::UncertaintyReading, DesignPoint)],
) -> Result<RecordBatch, IoError> {
    let b = TableBuilder::new("analysis_design_map")
        .utf8("case", rows.iter().map(|r| r.0.as_str()))
        .utf8("reading", rows.iter().map(|r| r.1.name()));
    field_columns!(b, rows, |r| r.2;
        f64: alpha, beta_s, mean_assistance, point_assistance_margin, comfort_margin;
        bool: stable, passive)
    .opt_f64(
        "mu_robust_stability",
        rows.iter()
            .map(|r| finite(r.2.robust_stability_mu))
            .collect(),
    )
    .opt_f64(
        "mu_robust_performance",
        rows.iter()
            .map(|r| finite(r.2.robust_performance_mu))
            .collect(),
    )
    .bool("feasible", rows.iter().map(|r| r.2.feasible).collect())
    .finish()
}

/// The `analysis_design` table: the optimum of each case and reading.
pub fn designs(rows: &[DesignRow]) -> Result<RecordBatch, IoError> {
    let opt = |f: fn(&DesignPoint) -> f64| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| r.optimum.as_ref().map(f).and_then(finite))
            .collect()
    };
    let published = |f: fn(&Published) -> Option<f64>| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| r.published.as_ref().and_then(f))
            .collect()
    };
    TableBuilder::new("analysis_design")
        .utf8("case", rows.iter().map(|r| r.case.as_str()))
        .utf8("reading", rows.iter().map(|r| r.reading.name()))
        .bool("found", rows.iter().map(|r| r.optimum.is_some()).collect())
        .opt_f64("alpha", opt(|p| p.alpha))
        .opt_f64("beta_s", opt(|p| p.beta_s))
        .opt_f64("mean_assistance", opt(|p| p.mean_assistance))
        .opt_f64(
            "point_assistance_margin",
            opt(|p| p.point_assistance_margin),
        )
        .opt_f64("comfort_margin", opt(|p| p.comfort_margin))
        .opt_f64("mu_robust_stability", opt(|p| p.robust_stability_mu))
        .opt_f64("mu_robust_performance", opt(|p| p.robust_performance_mu))
        .opt_f64("published_alpha", published(|p| p.alpha))
        .opt_f64("published_beta_s", published(|p| p.beta_s))
        .opt_f64(
            "published_mean_assistance",
            published(|p| Some(p.mean_assistance)),
        )
        .opt_f64(
            "mean_assistance_at_published",
            rows.iter()
                .map(|r| r.at_published.map(|p| p.mean_assistance))
                .collect(),
        )
        .column(
            "feasible_at_published",
            std::sync::Arc::new(arrow_array::BooleanArray::from(
                rows.iter()
                    .map(|r| r.at_published.map(|p| p.feasible))
                    .collect::<Vec<Option<bool>>>(),
            )),
        )
        .finish()
}
