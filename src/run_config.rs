//! One configuration file for `emgpipe run --config run.toml`: a section per stage, each in the
//! format of that stage's own `--*-config` file. `emgpipe config --defaults` prints the
//! defaults, generated from the stage structs (so the printout cannot drift from the code).

use std::path::Path;

use anyhow::{Context, Result};
use emgpipe_analyze::AnalyzeConfig;
use emgpipe_calibrate::CalibrateConfig;
use emgpipe_condition::ConditionConfig;
use emgpipe_replay::ReplayConfig;

/// Every stage's settings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunConfig {
    pub condition: ConditionConfig,
    pub calibration: CalibrateConfig,
    pub replay: ReplayConfig,
    pub analyze: AnalyzeConfig,
}

/// The sections a run file may have, with what they configure (printed as their comments).
const SECTIONS: [(&str, &str); 4] = [
    (
        "condition",
        "EMG filter chain, envelope, normalization, knee kinematics, Eq. 12–13 torque (ConditionConfig).",
    ),
    (
        "calibration",
        "Paper 000 §3.1 calibration (CalibrateConfig). `preset` picks the starting point\n# (karavas2015 or gait); the other keys override it, as in --calibration-config.",
    ),
    (
        "replay",
        "Controller studies: sit-to-stand (paper 000 §6.2), VSwing/OFAC (paper 001), recorded\n# trials (ReplayConfig).",
    ),
    (
        "analyze",
        "Analyses: tele-impedance Bode, poles and quadratic stability (paper 000 §6.2–6.3),\n# the robust OFAC design (paper 001 Eq. 14) (AnalyzeConfig; docs/analysis.md).",
    ),
];

impl RunConfig {
    /// Parses a run file. Unknown sections or keys are errors naming them; the calibration
    /// section is resolved through its preset like a `--calibration-config` file.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let mut table: toml::Table =
            toml::from_str(text).with_context(|| format!("parsing {origin}"))?;
        if let Some(key) = table
            .keys()
            .find(|k| !SECTIONS.iter().any(|(name, _)| name == k))
        {
            anyhow::bail!(
                "{origin}: unknown section [{key}] (known: {})",
                SECTIONS.map(|(n, _)| n).join(", ")
            );
        }
        let mut section = |name: &str| -> Result<toml::Table> {
            match table.remove(name) {
                None => Ok(toml::Table::new()),
                Some(toml::Value::Table(t)) => Ok(t),
                Some(other) => anyhow::bail!("{origin}: [{name}] must be a table, not {other}"),
            }
        };
        let condition: ConditionConfig = toml::Value::Table(section("condition")?)
            .try_into()
            .with_context(|| format!("{origin}: [condition]"))?;
        let calibration = CalibrateConfig::from_toml_str(&section("calibration")?.to_string())
            .map_err(|e| anyhow::anyhow!("{origin}: [calibration] {e}"))?;
        let replay: ReplayConfig = toml::Value::Table(section("replay")?)
            .try_into()
            .with_context(|| format!("{origin}: [replay]"))?;
        let analyze: AnalyzeConfig = toml::Value::Table(section("analyze")?)
            .try_into()
            .with_context(|| format!("{origin}: [analyze]"))?;
        Ok(Self {
            condition,
            calibration,
            replay,
            analyze,
        })
    }

    /// Checks every section once, before any work: each stage's own `validate`, the condition
    /// section against the dataset's rates when a manifest is given, and what spans sections
    /// ([`check_design_source`]). An error names the origin (the run file) and the section.
    pub fn validate_for(
        &self,
        manifest: Option<&emgpipe_io::Manifest>,
        origin: &str,
    ) -> Result<()> {
        if let Some(manifest) = manifest {
            self.condition
                .validate_for(manifest)
                .map_err(|e| anyhow::anyhow!("{origin}: [condition] {e}"))?;
        }
        self.replay
            .validate()
            .map_err(|e| anyhow::anyhow!("{origin}: [replay] {e}"))?;
        self.analyze
            .validate()
            .map_err(|e| anyhow::anyhow!("{origin}: [analyze] {e}"))?;
        check_design_source(&self.replay, &self.analyze)
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))
    }

    pub fn from_path(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The configuration as a commented TOML run file (what `emgpipe config --defaults`
    /// prints for the defaults).
    pub fn to_commented_toml(&self) -> Result<String> {
        let mut out = String::from(
            "# emgpipe run configuration: `emgpipe run --dataset … --config run.toml`.\n\
             # Every key is optional; a missing one keeps the value shown here. Each section has the\n\
             # format of its stage's own file (--condition-config, --calibration-config,\n\
             # --replay-config). Field documentation: docs/<stage>.md and `cargo doc` of each stage crate.\n",
        );
        let values = [
            toml::Table::try_from(&self.condition)?,
            toml::Table::try_from(&self.calibration)?,
            toml::Table::try_from(&self.replay)?,
            toml::Table::try_from(&self.analyze)?,
        ];
        for ((name, about), values) in SECTIONS.iter().zip(values) {
            let mut wrapped = toml::Table::new();
            wrapped.insert(name.to_string(), toml::Value::Table(values));
            out.push_str(&format!("\n# [{name}]: {about}\n"));
            out.push_str(&toml::to_string(&wrapped)?);
        }
        Ok(out)
    }
}

/// Checks what spans two sections, before any work: a VSwing replay whose OFAC gains are
/// `designed` needs the analysis to design that case under that reading of Δ.
pub fn check_design_source(replay: &ReplayConfig, analyze: &AnalyzeConfig) -> Result<(), String> {
    let v = &replay.vswing;
    if !v.enabled || v.gains != emgpipe_replay::GainSource::Designed {
        return Ok(());
    }
    if !analyze.ofac.enabled {
        return Err(
            "[replay] vswing.gains = \"designed\" needs the OFAC design: set [analyze] ofac.enabled = true"
                .into(),
        );
    }
    if !analyze.ofac.cases.iter().any(|c| c.name == v.design_case) {
        return Err(format!(
            "[replay] vswing.design_case = {:?} is not a case of [analyze.ofac] (cases: {})",
            v.design_case,
            analyze
                .ofac
                .cases
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if !analyze
        .ofac
        .readings
        .iter()
        .any(|r| r.name() == v.design_reading)
    {
        return Err(format!(
            "[replay] vswing.design_reading = {:?} is not a reading of [analyze] ofac.readings ({})",
            v.design_reading,
            analyze
                .ofac
                .readings
                .iter()
                .map(|r| r.name())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_defaults_parse_back_to_the_defaults() {
        let text = RunConfig::default().to_commented_toml().unwrap();
        assert!(text.contains("# [condition]") && text.contains("[calibration]"));
        let back = RunConfig::from_toml_str(&text, "defaults").unwrap();
        assert_eq!(back, RunConfig::default());
    }

    #[test]
    fn a_gait_run_file_resolves_its_preset_and_refuses_unknown_sections() {
        let config = RunConfig::from_toml_str(
            "[calibration]\npreset = \"gait\"\n[condition]\nkinematics_cutoff_hz = 8.0\n",
            "run.toml",
        )
        .unwrap();
        assert_eq!(config.calibration, CalibrateConfig::preset("gait").unwrap());
        assert_eq!(config.condition.kinematics_cutoff_hz, 8.0);
        let e = RunConfig::from_toml_str("[calibrate]\n", "run.toml").unwrap_err();
        assert!(e.to_string().contains("unknown section [calibrate]"), "{e}");
        let e = RunConfig::from_toml_str("[condition]\nband_pas = 1\n", "run.toml").unwrap_err();
        assert!(format!("{e:#}").contains("band_pas"), "{e:#}");
    }

    #[test]
    fn designed_gains_need_the_case_and_reading_in_the_analysis() {
        let mut c = RunConfig::from_toml_str(
            "[replay.vswing]\ngains = \"designed\"\ndesign_case = \"simulation_1_relaxed\"\n",
            "run.toml",
        )
        .unwrap();
        check_design_source(&c.replay, &c.analyze).unwrap();
        let refused = |c: &RunConfig, needles: &[&str]| {
            let e = check_design_source(&c.replay, &c.analyze).unwrap_err();
            for needle in needles {
                assert!(e.contains(needle), "{needle:?} not in: {e}");
            }
        };
        c.replay.vswing.design_case = "simulation_9".into();
        refused(
            &c,
            &["design_case = \"simulation_9\"", "simulation_1_relaxed"],
        );
        c.replay.vswing.design_case = "simulation_1".into();
        c.replay.vswing.design_reading = "real_imaginary".into();
        refused(&c, &["design_reading", "complex_repeated"]);
        c.replay.vswing.design_reading = "complex_repeated".into();
        c.analyze.ofac.enabled = false;
        refused(&c, &["ofac.enabled"]);
        // Configured gains need nothing of the analysis.
        c.replay.vswing.gains = emgpipe_replay::GainSource::Configured;
        check_design_source(&c.replay, &c.analyze).unwrap();
    }
}
