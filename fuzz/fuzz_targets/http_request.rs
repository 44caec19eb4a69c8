//! The HTTP request decoding (multipart and JSON bodies) and the admission checks.
//! The body is `ryolo::fuzzing::http_request`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::http_request(data));
