//! PNG/JPEG decoding under a pixel limit: no panic, no allocation beyond the limit's worth
//! The body is `ryolo::fuzzing::image`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::image(data));
