//! A whole MCAP trial read from arbitrary bytes (summary, chunks, records, messages).
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

mod fixtures;

fuzz_target!(|data: &[u8]| {
    // libfuzzer-sys aborts on any panic, even one caught: ingest contains the panics of the
    // mcap crate itself (see mcap_reader::contain_panic), so restore a quiet hook; a panic that
    // escapes read_mcap_trial still aborts through libfuzzer-sys's catch_unwind.
    static QUIET: OnceLock<()> = OnceLock::new();
    QUIET.get_or_init(|| std::panic::set_hook(Box::new(|_| {})));
    let m = fixtures::manifest("mcap", |_| {});
    let _ = emgpipe_ingest::mcap_reader::read_mcap_trial(data, m, &m.trials[0]);
});
