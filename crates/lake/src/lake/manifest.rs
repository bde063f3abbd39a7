//! The `manifest` table: what every source file was when `index` last read it.
//!
//! It is what makes `index` incremental: a file with the size and mtime its row records is not
//! read again, a changed one is re-read, and one gone from its root is retracted. Rows are keyed
//! by the file's identity (`source_key`), not its path, so an archive found under another mount
//! point is recognised and its paths are rewritten instead of its files read again.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Int32Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{ArrowError, SchemaRef};

use super::read::{column, text};
use crate::archive::ArchiveLimits;
use crate::decode::DecodeOptions;
use super::tables::named_batch;
use super::{Lake, LakeError};

/// The table's name.
pub const MANIFEST: &str = "manifest";

/// One `manifest` row.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ManifestRow {
    /// `sequences.source_path`: where it was last found.
    pub source_path: String,
    /// `sequences.source_key`: what it is.
    pub source_key: String,
    /// The ROOT it was found under.
    pub root: String,
    /// Bytes when last read.
    pub size: i64,
    /// Modification time when last read, ns since the epoch.
    pub mtime: i64,
    /// BLAKE3 of the bytes, when they could be read.
    pub content_hash: Option<String>,
    /// 'ok' or 'error'.
    pub status: String,
    /// Rows in `sequences`.
    pub takes: i32,
    /// Hash of the settings it was read with.
    pub settings: String,
    /// [`ReadOptions`] as JSON; `None` in rows written before the column existed.
    pub read_options: Option<String>,
    /// The run that last read it.
    pub last_run: String,
}

/// What a file was read with. A stage that reads a source file again (the graph export) uses
/// these, so a file indexed with raised limits is read again under the same limits.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReadOptions {
    /// Decoder settings and limits.
    pub decode: DecodeOptions,
    /// Limits for archives read in place.
    pub archive: ArchiveLimits,
}

impl ReadOptions {
    /// The JSON the manifest stores.
    pub fn to_json(&self) -> String {
        // A struct of numbers and bools always serializes.
        serde_json::to_string(self).unwrap_or_default()
    }
}

impl ManifestRow {
    /// The options the file was read with: those recorded, else (a row from before they were
    /// recorded, or one that does not parse) the defaults, which is what such rows were read with
    /// unless limits were raised.
    pub fn read_options(&self) -> ReadOptions {
        self.read_options.as_deref().and_then(|j| serde_json::from_str(j).ok()).unwrap_or_default()
    }
}

/// Every manifest row by identity, `source_key` (empty for a lake that has none yet). Rows
/// written before identities were recorded get the key a crawl of their ROOT would give.
pub fn read(lake: &Lake) -> Result<BTreeMap<String, ManifestRow>, LakeError> {
    let mut out = BTreeMap::new();
    for b in lake.read_table(MANIFEST)? {
        let t = MANIFEST;
        let path = column::<StringArray>(&b, t, "source_path")?;
        let keys = super::read::SourceKeys::of(&b, t)?;
        let root = column::<StringArray>(&b, t, "root")?;
        let size = column::<Int64Array>(&b, t, "size")?;
        let mtime = column::<Int64Array>(&b, t, "mtime")?;
        let hash = column::<StringArray>(&b, t, "content_hash")?;
        let status = column::<StringArray>(&b, t, "status")?;
        let takes = column::<Int32Array>(&b, t, "takes")?;
        let settings = column::<StringArray>(&b, t, "settings")?;
        let last_run = column::<StringArray>(&b, t, "last_run")?;
        // Absent from part files written before it existed.
        let read_options = b.column_by_name("read_options").and_then(|c| c.as_any().downcast_ref::<StringArray>());
        for i in 0..b.num_rows() {
            let row = ManifestRow {
                source_path: text(path, i),
                source_key: keys.key(i).0,
                root: text(root, i),
                size: size.value(i),
                mtime: mtime.value(i),
                content_hash: Some(text(hash, i)).filter(|h| !h.is_empty()),
                status: text(status, i),
                takes: takes.value(i),
                settings: text(settings, i),
                read_options: read_options.filter(|c| c.is_valid(i)).map(|c| c.value(i).to_string()),
                last_run: text(last_run, i),
            };
            out.insert(row.source_key.clone(), row);
        }
    }
    Ok(out)
}

/// A batch of manifest rows.
pub fn batch(schema: &SchemaRef, rows: &[ManifestRow]) -> Result<RecordBatch, ArrowError> {
    let strings = |f: fn(&ManifestRow) -> &str| -> ArrayRef { Arc::new(StringArray::from_iter_values(rows.iter().map(f))) };
    named_batch(
        schema,
        vec![
            ("source_path", strings(|r| &r.source_path)),
            ("source_key", strings(|r| &r.source_key)),
            ("root", strings(|r| &r.root)),
            ("size", Arc::new(Int64Array::from_iter_values(rows.iter().map(|r| r.size)))),
            ("mtime", Arc::new(Int64Array::from_iter_values(rows.iter().map(|r| r.mtime)))),
            ("content_hash", Arc::new(StringArray::from_iter(rows.iter().map(|r| r.content_hash.as_deref())))),
            ("status", strings(|r| &r.status)),
            ("takes", Arc::new(Int32Array::from_iter_values(rows.iter().map(|r| r.takes)))),
            ("settings", strings(|r| &r.settings)),
            ("read_options", Arc::new(StringArray::from_iter(rows.iter().map(|r| r.read_options.as_deref())))),
            ("last_run", strings(|r| &r.last_run)),
        ],
    )
}

/// Names the manifest version a shard was planned against: its part files' names. Two plans
/// with the same fingerprint saw the same manifest.
pub fn fingerprint(lake: &Lake) -> Result<String, LakeError> {
    let files = lake.table_files(MANIFEST)?;
    let names: Vec<String> = files.iter().filter_map(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
    Ok(names.join(","))
}
