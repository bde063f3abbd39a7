#![no_main]
//! Fuzz target: see `motionlake::fuzzing::bvh`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::bvh(data));
