//! Delimited-text parsing (every delimiter and policy) and the delimited trial reader.
#![no_main]

use std::sync::OnceLock;

use emgpipe_ingest::text::delimited::{parse_delimited, BadFieldPolicy, DelimitedOptions};
use emgpipe_io::Manifest;
use libfuzzer_sys::fuzz_target;

const MANIFEST: &str = r#"
manifest_version = 1
[dataset]
name = "fuzz"
format = "delimited"
[sensors]
emg_rate_hz = 1000.0
emg_adc_bits = 14
emg_volts_per_count = 0.0000005
[delimited]
delimiter = "\t"
header_lines = 2
columns = ["RF", "BF", "FX"]
emg_unit = "mV"
knee_angle = { column = "FX", unit = "deg" }
header_style = "datalog"
bad_fields = "missing"
[[channels]]
name = "RF"
muscle = "rectus_femoris"
[[channels]]
name = "BF"
muscle = "biceps_femoris"
[[subjects]]
id = "S"
[[trials]]
subject = "S"
id = "T"
task = "gait"
role = "unassigned"
path = "T.txt"
"#;

fn manifest() -> &'static Manifest {
    static M: OnceLock<Manifest> = OnceLock::new();
    M.get_or_init(|| Manifest::from_toml(MANIFEST, "fuzz.toml".as_ref()).unwrap())
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let text = String::from_utf8_lossy(rest);
    let delimiter = [Some('\t'), Some(','), Some(';'), None][(selector & 3) as usize];
    let names = ["a".to_string(), "b".to_string()];
    let _ = parse_delimited(
        &text,
        &DelimitedOptions {
            delimiter,
            header_lines: ((selector >> 2) & 3) as usize,
            columns: (selector & 16 != 0).then_some(&names[..]),
            bad_fields: if selector & 32 != 0 {
                BadFieldPolicy::Missing
            } else {
                BadFieldPolicy::Reject
            },
        },
    );
    let m = manifest();
    let _ = emgpipe_ingest::delimited_reader::read_delimited_trial(&text, m, &m.trials[0]);
});
