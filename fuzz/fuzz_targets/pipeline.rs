//! The pipeline past the parsers (segmentation, region planning, a stub detector's arbitrary
//! boxes, fusion) on arbitrary finite point clouds, image sizes, cameras and modes.
//! The body is `ryolo::fuzzing::pipeline`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::pipeline(data));
