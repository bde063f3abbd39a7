#![no_main]
//! Fuzz target: see `motionlake::fuzzing::labels_parquet`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| motionlake::fuzzing::labels_parquet(data));
