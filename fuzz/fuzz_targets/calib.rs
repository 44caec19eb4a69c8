//! KITTI calib text: parse, and for what parses, the projection helpers on it.
//! The body is `ryolo::fuzzing::calib`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::calib(data));
