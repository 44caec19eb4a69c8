//! KITTI label_2 text: parse, and a parsed line printed again parses to the same kind.
//! The body is `ryolo::fuzzing::labels`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::labels(data));
