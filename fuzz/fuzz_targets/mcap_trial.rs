//! A whole MCAP trial read from arbitrary bytes (summary, chunks, records, messages).
#![no_main]

use std::sync::OnceLock;

use emgpipe_io::Manifest;
use libfuzzer_sys::fuzz_target;

const MANIFEST: &str = r#"
manifest_version = 1
[dataset]
name = "fuzz"
format = "mcap"
[sensors]
emg_rate_hz = 1000.0
encoder_rate_hz = 100.0
emg_adc_bits = 16
emg_volts_per_count = 0.0001
[mcap]
emg_topic = "/emg/raw"
joint_state_topic = "/joint_states"
time_source = "log_time"
knee_joint = "knee"
motor_joint = "exo_motor"
spring_joint = "exo_spring"
[[channels]]
name = "emg_rf"
muscle = "rectus_femoris"
[[subjects]]
id = "S"
[[trials]]
subject = "S"
id = "T"
task = "flexion"
role = "calibration"
path = "T.mcap"
"#;

fn manifest() -> &'static Manifest {
    static M: OnceLock<Manifest> = OnceLock::new();
    M.get_or_init(|| Manifest::from_toml(MANIFEST, "fuzz.toml".as_ref()).unwrap())
}

fuzz_target!(|data: &[u8]| {
    // libfuzzer-sys aborts on any panic, even one caught: ingest contains the panics of the
    // mcap crate itself (see mcap_reader::contain_panic), so restore a quiet hook; a panic that
    // escapes read_mcap_trial still aborts through libfuzzer-sys's catch_unwind.
    static QUIET: OnceLock<()> = OnceLock::new();
    QUIET.get_or_init(|| std::panic::set_hook(Box::new(|_| {})));
    let m = manifest();
    let _ = emgpipe_ingest::mcap_reader::read_mcap_trial(data, m, &m.trials[0]);
});
