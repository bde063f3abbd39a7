#![no_main]
//! Fuzz target: see `motionlake::fuzzing::pipeline`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::pipeline(data));
