//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use arrow_array::{Array, RecordBatch, StringArray};

/// The shared corpus, or None (with a message) where this checkout has none.
pub fn corpus(sub: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus").join(sub);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIP: {} is absent", p.display());
        None
    }
}

/// The project's sample data.
pub fn sample_data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data")
}

/// Rows in a set of batches.
pub fn rows(batches: &[RecordBatch]) -> usize {
    batches.iter().map(|b| b.num_rows()).sum()
}

/// All values of a string column, across batches (nulls as None).
pub fn strings(batches: &[RecordBatch], column: &str) -> Vec<Option<String>> {
    let mut out = Vec::new();
    for b in batches {
        let col = b.column_by_name(column).unwrap_or_else(|| panic!("no column {column}"));
        let col = col.as_any().downcast_ref::<StringArray>().unwrap_or_else(|| panic!("{column} is not utf8"));
        for i in 0..col.len() {
            out.push(col.is_valid(i).then(|| col.value(i).to_string()));
        }
    }
    out
}

/// The ONNX Runtime library, or `None` after a SKIP message. With `MOTIONLAKE_REQUIRE_ORT=1`
/// (set by `make test`) a missing library fails the test instead: CI must not skip silently.
pub fn ort_lib_or_skip() -> Option<PathBuf> {
    match motionlake::model::runtime::resolve_library(None) {
        Ok(p) => Some(p),
        Err(e) if std::env::var_os("MOTIONLAKE_REQUIRE_ORT").is_some_and(|v| v == "1") => {
            panic!("MOTIONLAKE_REQUIRE_ORT=1 but ONNX Runtime is not available: {e}")
        }
        Err(e) => {
            eprintln!("SKIP: ONNX Runtime is not available ({e})");
            None
        }
    }
}
