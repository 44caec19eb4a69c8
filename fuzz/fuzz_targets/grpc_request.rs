//! A protobuf DetectRequest off the wire: prost decoding, option conversion, admission.
//! The body is `ryolo::fuzzing::grpc_request`, which tests/fuzz_regressions.rs replays on the corpus.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ryolo::fuzzing::grpc_request(data));
