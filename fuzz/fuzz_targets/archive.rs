#![no_main]
//! Fuzz target: see `motionlake::fuzzing::archive`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::archive(data));
