#![no_main]
//! Fuzz target: see `motionlake::fuzzing::node_map`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::node_map(data));
