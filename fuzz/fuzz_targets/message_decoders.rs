//! Every message decoder ingest uses, on arbitrary bytes, in both encodings: errors, never panics.
#![no_main]

use emgpipe_io::msgs::{
    decode, EmgBatch, Float32MultiArray, Float64MultiArray, JointState, MessageEncoding,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for encoding in [MessageEncoding::Cdr, MessageEncoding::Json] {
        let _ = decode::<EmgBatch>(data, encoding);
        let _ = decode::<JointState>(data, encoding);
        let _ = decode::<Float64MultiArray>(data, encoding);
        let _ = decode::<Float32MultiArray>(data, encoding);
    }
});
