//! KITTI velodyne .bin parsing: any bytes give points or a typed error, never a panic.
//! The body is `ryolo::fuzzing::velodyne`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::velodyne(data));
