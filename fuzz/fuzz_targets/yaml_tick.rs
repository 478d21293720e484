//! Any bytes as a problem file: refused with a named error, or loaded and ticked with finite
//! outputs (`diffsim::fuzzing::yaml_and_ticks`, the property `tests/fuzz_corpus.rs` checks on
//! stable). `cargo +nightly fuzz run yaml_tick fuzz/corpus -- -max_total_time=600`
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    diffsim::fuzzing::yaml_and_ticks(data);
});
