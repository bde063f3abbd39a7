#![no_main]
//! Fuzz target: see `motionlake::fuzzing::joint_map`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::joint_map(data));
