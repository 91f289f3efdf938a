//! The ingest tests' fixture manifests, parsed once per process, so that the fuzzer reads what
//! the tests read.

use std::sync::OnceLock;

use emgpipe_io::Manifest;

/// `pipeline/ingest/tests/fixtures/manifests/<name>.toml`, parsed on first use and `adjust`ed.
/// A target asks for one name only, so one cell per process is enough.
pub fn manifest(name: &str, adjust: fn(&mut Manifest)) -> &'static Manifest {
    static M: OnceLock<Manifest> = OnceLock::new();
    M.get_or_init(|| {
        let text = match name {
            "mcap" => include_str!("../../pipeline/ingest/tests/fixtures/manifests/mcap.toml"),
            "opensim" => include_str!("../../pipeline/ingest/tests/fixtures/manifests/opensim.toml"),
            "delimited" => {
                include_str!("../../pipeline/ingest/tests/fixtures/manifests/delimited.toml")
            }
            other => panic!("no fixture manifest {other}"),
        };
        let mut m = Manifest::from_toml(text, "fuzz.toml".as_ref()).unwrap();
        adjust(&mut m);
        m
    })
}
