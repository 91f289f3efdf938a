//! Delimited-text parsing (every delimiter and policy) and the delimited trial reader.
#![no_main]

use emgpipe_ingest::text::delimited::{parse_delimited, BadFieldPolicy, DelimitedOptions};
use libfuzzer_sys::fuzz_target;

mod fixtures;

/// Two header lines (short inputs reach the data rows) and missing values for bad fields, the
/// policy with the most paths.
fn most_paths(m: &mut emgpipe_io::Manifest) {
    let layout = m.delimited.as_mut().expect("a delimited manifest");
    layout.header_lines = 2;
    layout.bad_fields = BadFieldPolicy::Missing;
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
    let m = fixtures::manifest("delimited", most_paths);
    let _ = emgpipe_ingest::delimited_reader::read_delimited_trial(&text, m, &m.trials[0]);
});
