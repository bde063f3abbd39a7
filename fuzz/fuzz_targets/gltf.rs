#![no_main]
//! Fuzz target: see `motionlake::fuzzing::gltf`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::gltf(data));
