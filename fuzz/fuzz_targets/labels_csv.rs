#![no_main]
//! Fuzz target: see `motionlake::fuzzing::labels_csv`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::labels_csv(data));
