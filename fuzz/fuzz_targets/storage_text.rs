//! OpenSim storage parsing and the OpenSim trial reader on arbitrary text.
#![no_main]

use emgpipe_ingest::opensim_reader::{read_opensim_trial, OpenSimTexts};
use libfuzzer_sys::fuzz_target;

mod fixtures;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = emgpipe_ingest::text::storage::parse_storage(&text);
    // The same text as every file of a trial, and split at form feeds: envelopes, kinematics,
    // dynamics, and (when the first byte is odd) MuscleAnalysis lengths and moment arms.
    let parts: Vec<&str> = text.splitn(5, '\u{c}').collect();
    let pick = |i: usize| parts.get(i).copied().unwrap_or(&text);
    let with_geometry = data.first().is_some_and(|b| b % 2 == 1);
    let m = fixtures::manifest("opensim", |_| {});
    let _ = read_opensim_trial(
        &OpenSimTexts {
            envelope: ("T/emg.sto", pick(0)),
            kinematics: ("T/ik.sto", pick(1)),
            dynamics: Some(("T/id.sto", pick(2))),
            muscle_analysis: with_geometry
                .then(|| (("T/length.sto", pick(3)), ("T/moment_arm.sto", pick(4)))),
        },
        m,
        &m.trials[0],
    );
});
