#![no_main]
//! Fuzz target: see `motionlake::fuzzing::ranges`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::ranges(data));
