//! Nominal parameter sets from the ecosystem's files: a CEINMS subject XML for the muscle
//! properties, OpenSim sweep tables for the geometry of Eq. 6 and its multi-joint extension.
//!
//! - CEINMS subject XML (`<subject><mtuSet><mtu>` or `<muscle>` elements): `maxIsometricForce`
//!   times `strengthCoefficient` is Fmax (CEINMS scales the force by the coefficient, so the
//!   product is the force the subject's model uses), `pennationAngle` [deg] is ψo,
//!   `optimalFiberLength` lo_m, `tendonSlackLength` l_s^t, all in SI units.
//! - OpenSim model (`.osim`, [`read_osim_muscles`]): the same four properties from each
//!   muscle's `max_isometric_force`, `pennation_angle_at_optimal` [rad],
//!   `optimal_fiber_length` and `tendon_slack_length`; strength coefficient 1.
//! - Sweep tables (CSV with a header, as `tools/sweep_gait2392.py` of the CEINMS-RT data
//!   writes them): `knee_angle_r_deg`, the second joint's column (`hip_flexion_r_deg` or
//!   `ankle_angle_r_deg`), `lmt_<unit>_r` [m] and `ma_knee_<unit>_r` [m] (OpenSim's moment arm
//!   about `knee_angle_r`, positive towards extension, which equals this project's r = ∂l/∂θ
//!   for θ = −knee_angle_r).

use crate::geometry::fit_geometry;
use crate::muscle::{Muscle, SecondJoint};
use crate::params::{MuscleRecord, ParameterSet};

/// One muscle's properties as a CEINMS subject file gives them.
#[derive(Debug, Clone, PartialEq)]
pub struct CeinmsMuscle {
    /// The unit's name, e.g. `vas_lat_r`.
    pub name: String,
    /// `maxIsometricForce` [N].
    pub max_isometric_force_n: f64,
    /// `strengthCoefficient` (1 when absent): the force scales by it.
    pub strength_coefficient: f64,
    /// `pennationAngle` [deg].
    pub pennation_deg: f64,
    /// `optimalFiberLength` [m].
    pub optimal_fiber_length_m: f64,
    /// `tendonSlackLength` [m].
    pub tendon_slack_length_m: f64,
    /// The activation filter's C1, when given.
    pub activation_c1: Option<f64>,
    /// The activation filter's C2, when given.
    pub activation_c2: Option<f64>,
    /// The activation's shape factor (A of Eq. 1), when given.
    pub shape_factor: Option<f64>,
}

/// Reads every muscle of a CEINMS subject XML. Errors name the muscle and the element.
pub fn read_ceinms_subject(text: &str, origin: &str) -> Result<Vec<CeinmsMuscle>, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("{origin}: {e}"))?;
    let mut out = Vec::new();
    for node in doc
        .descendants()
        .filter(|n| n.has_tag_name("muscle") || n.has_tag_name("mtu"))
    {
        let child = |tag: &str| {
            node.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.text())
                .map(str::trim)
        };
        let Some(name) = child("name") else { continue };
        let number = |tag: &str| -> Result<f64, String> {
            let text = child(tag).ok_or_else(|| format!("{origin}: muscle {name}: no <{tag}>"))?;
            text.parse()
                .map_err(|_| format!("{origin}: muscle {name}: <{tag}> is not a number: {text:?}"))
        };
        let optional = |tag: &str| child(tag).and_then(|t| t.parse().ok());
        out.push(CeinmsMuscle {
            name: name.to_string(),
            max_isometric_force_n: number("maxIsometricForce")?,
            strength_coefficient: optional("strengthCoefficient").unwrap_or(1.0),
            pennation_deg: number("pennationAngle")?,
            optimal_fiber_length_m: number("optimalFiberLength")?,
            tendon_slack_length_m: number("tendonSlackLength")?,
            activation_c1: optional("C1"),
            activation_c2: optional("C2"),
            shape_factor: optional("shapeFactor"),
        });
    }
    if out.is_empty() {
        return Err(format!("{origin}: no <muscle> or <mtu> elements"));
    }
    Ok(out)
}

/// Reads the muscle properties of an OpenSim model file (`.osim`) in the same terms as a CEINMS
/// subject: every force element with `max_isometric_force`, `optimal_fiber_length`,
/// `tendon_slack_length` and `pennation_angle_at_optimal` children. That is the property set
/// of OpenSim's `Muscle` base class, so Thelen2003Muscle (gait2392), Millard2012Equilibrium-
/// and DeGrooteFregly2016Muscle all read alike. OpenSim stores the pennation in radians; it is
/// returned in degrees like CEINMS's. An OpenSim model has no strength coefficient (1.0) and
/// no CEINMS activation coefficients (`None`). Muscles that are not `appliesForce` are skipped:
/// OpenSim leaves them out of every analysis.
pub fn read_osim_muscles(text: &str, origin: &str) -> Result<Vec<CeinmsMuscle>, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("{origin}: {e}"))?;
    let mut out = Vec::new();
    for node in doc.descendants().filter(|n| {
        n.is_element()
            && n.attribute("name").is_some()
            && n.children().any(|c| c.has_tag_name("max_isometric_force"))
    }) {
        let name = node.attribute("name").unwrap_or_default();
        let child = |tag: &str| {
            node.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.text())
                .map(str::trim)
        };
        if child("appliesForce") == Some("false") {
            continue;
        }
        let class = node.tag_name().name();
        let number = |tag: &str| -> Result<f64, String> {
            let text = child(tag).ok_or_else(|| format!("{origin}: {class} {name}: no <{tag}>"))?;
            text.parse()
                .map_err(|_| format!("{origin}: {class} {name}: <{tag}> is not a number: {text:?}"))
        };
        out.push(CeinmsMuscle {
            name: name.to_string(),
            max_isometric_force_n: number("max_isometric_force")?,
            strength_coefficient: 1.0,
            pennation_deg: number("pennation_angle_at_optimal")?.to_degrees(),
            optimal_fiber_length_m: number("optimal_fiber_length")?,
            tendon_slack_length_m: number("tendon_slack_length")?,
            activation_c1: None,
            activation_c2: None,
            shape_factor: None,
        });
    }
    if out.is_empty() {
        return Err(format!(
            "{origin}: no muscle elements (a force with <max_isometric_force>)"
        ));
    }
    Ok(out)
}

/// A calibrated unit's properties in a CEINMS subject file's terms (see
/// [`write_ceinms_subject`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CeinmsUpdate {
    /// The unit's name in the subject file, e.g. `vas_lat_r`.
    pub unit: String,
    /// Fmax [N], calibrated: written as `strengthCoefficient` = Fmax / `maxIsometricForce`.
    pub max_force_n: f64,
    /// ψ at optimal fiber length [deg], calibrated.
    pub pennation_deg: f64,
    /// Optimal fiber length [m], calibrated.
    pub optimal_fiber_length_m: f64,
    /// Tendon slack length [m]: the nominal value shifted opposite to C0's calibrated shift.
    pub tendon_slack_length_m: f64,
}

/// A CEINMS subject XML with calibrated values: `template` (the subject's own file, the one its
/// nominal set came from) with, for each unit of `updates`, the text of `strengthCoefficient`,
/// `pennationAngle`, `optimalFiberLength` and `tendonSlackLength` replaced. Every other byte
/// stays as it was (comments, curves, other muscles, the DoF list), so CEINMS reads the file as
/// before. `maxIsometricForce` is kept: CEINMS multiplies it by the strength coefficient, as
/// its own calibration does, so the calibrated Fmax goes into the coefficient. Errors name the
/// unit and the missing element.
pub fn write_ceinms_subject(
    template: &str,
    origin: &str,
    updates: &[CeinmsUpdate],
) -> Result<String, String> {
    let doc = roxmltree::Document::parse(template).map_err(|e| format!("{origin}: {e}"))?;
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    for update in updates {
        let unit = &update.unit;
        let node = doc
            .descendants()
            .filter(|n| n.has_tag_name("muscle") || n.has_tag_name("mtu"))
            .find(|n| {
                n.children()
                    .find(|c| c.has_tag_name("name"))
                    .and_then(|c| c.text())
                    .is_some_and(|t| t.trim() == unit)
            })
            .ok_or_else(|| format!("{origin}: no muscle {unit}"))?;
        let text_of = |tag: &str| {
            node.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.first_child().filter(|t| t.is_text()))
                .ok_or_else(|| format!("{origin}: muscle {unit}: no <{tag}> with a value"))
        };
        let max_isometric: f64 = text_of("maxIsometricForce")?
            .text()
            .unwrap_or_default()
            .trim()
            .parse()
            .map_err(|_| format!("{origin}: muscle {unit}: <maxIsometricForce> is not a number"))?;
        if max_isometric.is_nan() || max_isometric <= 0.0 {
            return Err(format!(
                "{origin}: muscle {unit}: <maxIsometricForce> must be > 0, not {max_isometric}"
            ));
        }
        for (tag, value) in [
            ("strengthCoefficient", update.max_force_n / max_isometric),
            ("pennationAngle", update.pennation_deg),
            ("optimalFiberLength", update.optimal_fiber_length_m),
            ("tendonSlackLength", update.tendon_slack_length_m),
        ] {
            if !value.is_finite() {
                return Err(format!("muscle {unit}: {tag} would be {value}"));
            }
            edits.push((text_of(tag)?.range(), format!("{value}")));
        }
    }
    edits.sort_by_key(|(range, _)| std::cmp::Reverse(range.start));
    let mut out = template.to_string();
    for (range, text) in edits {
        out.replace_range(range, &text);
    }
    Ok(out)
}

/// A CSV table of numbers with a header row.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepTable {
    /// The file it was read from, for errors.
    pub origin: String,
    /// The column names.
    pub header: Vec<String>,
    /// The rows, each as long as the header.
    pub rows: Vec<Vec<f64>>,
}

impl SweepTable {
    /// Parses a CSV with a header row; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, String> {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| format!("{origin}: empty file"))?
            .split(',')
            .map(|h| h.trim().to_string())
            .collect();
        let mut rows = Vec::new();
        for (k, line) in lines.enumerate() {
            let row: Result<Vec<f64>, _> = line.split(',').map(|v| v.trim().parse()).collect();
            let row = row.map_err(|_| format!("{origin}: line {}: not all numbers", k + 2))?;
            if row.len() != header.len() {
                return Err(format!(
                    "{origin}: line {}: {} fields, the header has {}",
                    k + 2,
                    row.len(),
                    header.len()
                ));
            }
            rows.push(row);
        }
        Ok(Self {
            origin: origin.to_string(),
            header,
            rows,
        })
    }

    /// The column named `name`.
    pub fn column(&self, name: &str) -> Result<Vec<f64>, String> {
        let c = self
            .header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("{}: no column {name}", self.origin))?;
        Ok(self.rows.iter().map(|r| r[c]).collect())
    }
}

/// The sweep column of a second joint.
fn sweep_column(joint: SecondJoint) -> &'static str {
    match joint {
        SecondJoint::HipFlexion => "hip_flexion_r_deg",
        SecondJoint::AnkleAngle => "ankle_angle_r_deg",
    }
}

/// Fit quality of one unit's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryReport {
    /// The unit.
    pub muscle: Muscle,
    /// The sweep file its geometry was fitted to.
    pub sweep: String,
    /// RMS difference of the fitted length from the sweep's [m].
    pub length_rms_m: f64,
    /// RMS difference of the fitted moment arm from the sweep's [m].
    pub moment_arm_rms_m: f64,
}

/// A nominal set for `muscles`: properties from the CEINMS subject (`side` suffix, e.g. `_r`),
/// geometry fitted to the sweeps (the one that varies the unit's second joint; a knee-only
/// unit takes the knee × hip sweep with the hip at 0), total degree `degree`. The activation
/// shape A is CEINMS's `shapeFactor` if it lies in (−3, 0), else −1.5 (the middle of Eq. 1's
/// range; CEINMS's own shape factors follow a different convention).
pub fn nominal_from_ceinms(
    name: &str,
    subject: &[CeinmsMuscle],
    side: &str,
    muscles: &[Muscle],
    knee_hip: &SweepTable,
    knee_ankle: &SweepTable,
    degree: u8,
) -> Result<(ParameterSet, Vec<GeometryReport>), String> {
    let mut records = Vec::new();
    let mut reports = Vec::new();
    for &m in muscles {
        let unit = format!("{}{side}", m.gait2392_name());
        let c = subject.iter().find(|c| c.name == unit).ok_or_else(|| {
            // The model's own names, those of this side first: another model's naming (e.g.
            // Rajagopal's `recfem_r` for gait2392's `rect_fem_r`) shows at once.
            let mut names: Vec<&str> = subject.iter().map(|c| c.name.as_str()).collect();
            names.sort_by_key(|n| !n.ends_with(side));
            names.truncate(40);
            format!(
                "the muscle properties have no muscle {unit} (for {}, by its gait2392 name with side {side:?}); the model's muscles are: {}",
                m.name(),
                names.join(", ")
            )
        })?;
        let joint = m.second_joint();
        let sweep = if joint == Some(SecondJoint::AnkleAngle) {
            knee_ankle
        } else {
            knee_hip
        };
        let knee_deg = sweep.column("knee_angle_r_deg")?;
        let length = sweep.column(&format!("lmt_{unit}"))?;
        let arm = sweep.column(&format!("ma_knee_{unit}"))?;
        // Knee-only units: the rows where every other joint is at 0.
        let second_deg = match joint {
            Some(j) => Some(sweep.column(sweep_column(j))?),
            None => None,
        };
        let keep: Vec<usize> = (0..knee_deg.len())
            .filter(|&i| {
                joint.is_some()
                    || sweep
                        .column("hip_flexion_r_deg")
                        .map(|h| h[i] == 0.0)
                        .unwrap_or(true)
            })
            .collect();
        let pick = |v: &[f64]| keep.iter().map(|&i| v[i]).collect::<Vec<_>>();
        let knee_rad: Vec<f64> = pick(&knee_deg).iter().map(|d| -d.to_radians()).collect();
        let second_rad: Option<Vec<f64>> =
            second_deg.map(|s| pick(&s).iter().map(|d| d.to_radians()).collect());
        let fit = fit_geometry(
            &knee_rad,
            joint.zip(second_rad.as_deref()),
            &pick(&length),
            &pick(&arm),
            degree,
        )
        .map_err(|e| format!("{}: {e}", m.name()))?;
        reports.push(GeometryReport {
            muscle: m,
            sweep: sweep.origin.clone(),
            length_rms_m: fit.length_rms_m,
            moment_arm_rms_m: fit.moment_arm_rms_m,
        });
        let shape = c
            .shape_factor
            .filter(|a| *a > -3.0 && *a < 0.0)
            .unwrap_or(-1.5);
        records.push(MuscleRecord {
            muscle: m,
            source_name: Some(unit),
            max_isometric_force_n: c.max_isometric_force_n * c.strength_coefficient,
            pennation_at_optimal_deg: c.pennation_deg,
            optimal_fiber_length_m: c.optimal_fiber_length_m,
            activation_shape: shape,
            length_c0_m: fit.knee.c0_m,
            length_c1_m_per_rad: fit.knee.c1_m_per_rad,
            length_c2_m_per_rad2: fit.knee.c2_m_per_rad2,
            tendon_slack_length_m: c.tendon_slack_length_m,
            geometry: fit.extension,
        });
    }
    let set = ParameterSet {
        name: name.to_string(),
        description: format!(
            "CEINMS subject properties (Fmax × strength coefficient) with Eq. 6 fitted to OpenSim sweeps, total degree {degree}"
        ),
        muscle: records,
    };
    set.validate(name).map_err(|e| e.to_string())?;
    Ok((set, reports))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lab's CEINMS subject file of two muscles: the template the writer edits.
    const TEMPLATE: &str = include_str!("../tests/fixtures/ceinms_subject.xml");

    /// An OpenSim model with two muscle classes, a muscle that applies no force and an actuator.
    const OSIM: &str = include_str!("../tests/fixtures/model.osim");

    #[test]
    fn an_osim_model_gives_each_force_applying_muscle_in_subject_terms() {
        let m = read_osim_muscles(OSIM, "m.osim").unwrap();
        let names: Vec<&str> = m.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["rect_fem_r", "vas_lat_r"]);
        assert_eq!(m[0].max_isometric_force_n, 1169.0);
        assert_eq!(m[0].optimal_fiber_length_m, 0.114);
        assert_eq!(m[0].tendon_slack_length_m, 0.31);
        assert!(
            (m[0].pennation_deg - 5.0).abs() < 1e-6,
            "{}",
            m[0].pennation_deg
        );
        assert_eq!(m[0].strength_coefficient, 1.0);
        assert_eq!(m[1].max_isometric_force_n, 1871.0);
    }

    #[test]
    fn an_osim_muscle_with_a_bad_property_is_named() {
        let bad = OSIM.replace("<tendon_slack_length>0.31<", "<tendon_slack_length>0,31<");
        let e = read_osim_muscles(&bad, "m.osim").unwrap_err();
        assert!(
            e.contains("m.osim")
                && e.contains("Thelen2003Muscle rect_fem_r")
                && e.contains("tendon_slack_length"),
            "{e}"
        );
        let none = read_osim_muscles("<OpenSimDocument/>", "e.osim").unwrap_err();
        assert!(
            none.contains("e.osim") && none.contains("no muscle"),
            "{none}"
        );
    }

    #[test]
    fn a_calibrated_subject_reads_back_with_its_values_and_nothing_else_changes() {
        let update = CeinmsUpdate {
            unit: "vas_lat_r".into(),
            max_force_n: 935.5,
            pennation_deg: 4.5,
            optimal_fiber_length_m: 0.084,
            tendon_slack_length_m: 0.1523,
        };
        let out = write_ceinms_subject(TEMPLATE, "t.xml", std::slice::from_ref(&update)).unwrap();
        let back = read_ceinms_subject(&out, "out.xml").unwrap();
        let vas = &back[0];
        assert_eq!(vas.name, "vas_lat_r");
        // CEINMS's force is maxIsometricForce × strengthCoefficient: the calibrated Fmax.
        assert!((vas.max_isometric_force_n * vas.strength_coefficient - 935.5).abs() < 1e-9);
        assert_eq!(vas.max_isometric_force_n, 1871.0);
        assert_eq!(vas.pennation_deg, 4.5);
        assert_eq!(vas.tendon_slack_length_m, 0.1523);
        assert_eq!(vas.activation_c1, Some(-0.5));
        // The other muscle, the comment and the layout are untouched.
        assert_eq!(back[1], read_ceinms_subject(TEMPLATE, "t.xml").unwrap()[1]);
        let changed: Vec<&str> = TEMPLATE
            .lines()
            .zip(out.lines())
            .filter(|(a, b)| a != b)
            .map(|(_, b)| b.trim())
            .collect();
        assert_eq!(
            changed,
            [
                "<pennationAngle>4.5</pennationAngle>",
                "<tendonSlackLength>0.1523</tendonSlackLength>",
                "<strengthCoefficient>0.5</strengthCoefficient>",
            ]
        );
        assert_eq!(TEMPLATE.lines().count(), out.lines().count());
    }

    #[test]
    fn a_unit_the_template_lacks_is_named() {
        let update = CeinmsUpdate {
            unit: "gaslat_r".into(),
            max_force_n: 1.0,
            pennation_deg: 1.0,
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.1,
        };
        let error = write_ceinms_subject(TEMPLATE, "t.xml", &[update]).unwrap_err();
        assert_eq!(error, "t.xml: no muscle gaslat_r");
        let missing = TEMPLATE.replace("<strengthCoefficient>0.25</strengthCoefficient>", "");
        let update = CeinmsUpdate {
            unit: "vas_lat_r".into(),
            max_force_n: 1.0,
            pennation_deg: 1.0,
            optimal_fiber_length_m: 0.1,
            tendon_slack_length_m: 0.1,
        };
        let error = write_ceinms_subject(&missing, "t.xml", &[update]).unwrap_err();
        assert_eq!(
            error,
            "t.xml: muscle vas_lat_r: no <strengthCoefficient> with a value"
        );
    }
}
