//! Writing `segments` and `frame_predictions`: new rows for one model, every other row kept.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::Arc;

use arrow_array::builder::StringBuilder;
use arrow_array::{ArrayRef, Float32Array, Float64Array, Int32Array, ListArray, RecordBatch, StringArray};
use arrow_schema::DataType;
use parquet::arrow::ProjectionMask;

use super::{PredictedSegment, SegmentError};
use crate::lake::schema::{list_item, SEGMENTS_TABLE};
use crate::lake::tables::named_batch;
use crate::lake::{Lake, LakeError, PartWriter, Snapshot, TableSchema, WriteLock};

/// Table of per-frame predictions.
pub const FRAME_PREDICTIONS: &str = "frame_predictions";
const TABLES: [&str; 2] = [SEGMENTS_TABLE, FRAME_PREDICTIONS];

/// The published part files of both tables, with the (model, take) pairs each holds.
#[derive(Debug, Default)]
pub struct Existing {
    /// Takes the model has rows for in `segments`, with the content hash they were made from.
    pub segmented: HashMap<String, String>,
    files: HashMap<&'static str, Vec<(PathBuf, HashSet<(String, String)>)>>,
}

fn parquet_err(path: &std::path::Path) -> impl Fn(parquet::errors::ParquetError) -> LakeError + '_ {
    move |source| LakeError::Parquet { path: path.to_path_buf(), source }
}

/// (model_id, sequence_id) pairs of one part file, reading only those columns (and, for
/// `segments`, each pair's content hash into `hashes`).
fn keys_of(path: &std::path::Path, table: &str, hashes: &mut HashMap<(String, String), String>) -> Result<HashSet<(String, String)>, LakeError> {
    let builder = crate::lake::open_parquet(path)?;
    let columns: &[&str] = if table == SEGMENTS_TABLE { &["sequence_id", "model_id", "content_hash"] } else { &["sequence_id", "model_id"] };
    let mask = ProjectionMask::columns(builder.parquet_schema(), columns.iter().copied());
    let mut out = HashSet::new();
    for batch in builder.with_projection(mask).build().map_err(parquet_err(path))? {
        let batch = batch.map_err(|e| LakeError::Parquet { path: path.to_path_buf(), source: e.into() })?;
        let (Some(ids), Some(models)) = (string_column(&batch, "sequence_id"), string_column(&batch, "model_id")) else {
            return Err(LakeError::Corrupt { table: table.to_string(), message: format!("{}: no sequence_id/model_id columns", path.display()) });
        };
        let content = string_column(&batch, "content_hash");
        for i in 0..batch.num_rows() {
            let key = (models.value(i).to_string(), ids.value(i).to_string());
            if let Some(c) = content {
                hashes.insert(key.clone(), c.value(i).to_string());
            }
            out.insert(key);
        }
    }
    Ok(out)
}

fn string_column<'a>(batch: &'a RecordBatch, name: &str) -> Option<&'a StringArray> {
    batch.column_by_name(name)?.as_any().downcast_ref::<StringArray>()
}

/// Reads which takes `model_id` has segmented and which files hold what.
pub fn existing(lake: &Lake, model_id: &str) -> Result<Existing, LakeError> {
    let mut out = Existing::default();
    for table in TABLES {
        let mut files = Vec::new();
        let mut hashes = HashMap::new();
        for path in lake.table_files(table)? {
            let keys = keys_of(&path, table, &mut hashes)?;
            files.push((path, keys));
        }
        if table == SEGMENTS_TABLE {
            out.segmented.extend(hashes.into_iter().filter(|((m, _), _)| m == model_id).map(|((_, s), h)| (s, h)));
        }
        out.files.insert(table, files);
    }
    Ok(out)
}

/// Writes one model's new rows into a snapshot of both tables.
pub struct SegmentWriter {
    snapshot: Snapshot,
    segments: PartWriter,
    predictions: PartWriter,
    model_id: String,
    run_id: String,
    /// `segments` rows of this model dropped because their takes are segmented again.
    pub replaced_segments: usize,
}

impl SegmentWriter {
    /// Starts the snapshot: part files without rows to replace are carried over as they are,
    /// files with some are rewritten without those rows.
    /// `lock` must have been held since `existing` was read.
    pub fn begin(lake: &Lake, lock: WriteLock, run_id: &str, model_id: &str, existing: &Existing, replacing: &HashSet<String>) -> Result<SegmentWriter, SegmentError> {
        let snapshot = lake.begin_snapshot_locked(lock, run_id, &TABLES)?;
        let seg_schema = TableSchema::load(SEGMENTS_TABLE)?;
        let pred_schema = TableSchema::load(FRAME_PREDICTIONS)?;
        let tag = format!("m{model_id}");
        let mut segments = snapshot.writer(&seg_schema, &tag);
        let mut predictions = snapshot.writer(&pred_schema, &tag);
        let mut replaced_segments = 0;
        for table in TABLES {
            let files = existing.files.get(table).map(Vec::as_slice).unwrap_or(&[]);
            let (mut keep, mut rewrite) = (Vec::new(), Vec::new());
            for (path, keys) in files {
                if keys.iter().any(|(m, s)| m == model_id && replacing.contains(s)) {
                    rewrite.push(path.clone());
                } else {
                    keep.push(path.clone());
                }
            }
            snapshot.carry_over(table, &keep)?;
            let writer = if table == SEGMENTS_TABLE { &mut segments } else { &mut predictions };
            for path in rewrite {
                let reader = crate::lake::open_parquet(&path)?.build().map_err(parquet_err(&path))?;
                for batch in reader {
                    let batch = batch.map_err(|e| LakeError::Parquet { path: path.clone(), source: e.into() })?;
                    let (Some(ids), Some(models)) = (string_column(&batch, "sequence_id"), string_column(&batch, "model_id")) else {
                        return Err(LakeError::Corrupt { table: table.to_string(), message: format!("{}: no sequence_id/model_id columns", path.display()) }.into());
                    };
                    // Rows come grouped by take: keep runs of rows, dropping the replaced ones.
                    let dropped = |i: usize| models.value(i) == model_id && replacing.contains(ids.value(i));
                    let mut i = 0;
                    while i < batch.num_rows() {
                        let d = dropped(i);
                        let start = i;
                        while i < batch.num_rows() && dropped(i) == d {
                            i += 1;
                        }
                        if d {
                            if table == SEGMENTS_TABLE {
                                replaced_segments += i - start;
                            }
                        } else {
                            writer.write(&batch.slice(start, i - start))?;
                        }
                    }
                }
            }
        }
        Ok(SegmentWriter { snapshot, segments, predictions, model_id: model_id.to_string(), run_id: run_id.to_string(), replaced_segments })
    }

    /// Writes one take's rows.
    pub fn write_take(
        &mut self,
        sequence_id: &str,
        content_hash: &str,
        fps: f64,
        labels: &[String],
        probabilities: &[f32],
        segments: &[PredictedSegment],
    ) -> Result<(), SegmentError> {
        fn arrow(table: &'static str) -> impl Fn(arrow_schema::ArrowError) -> SegmentError {
            move |e| SegmentError::Arrow { table: table.to_string(), message: e.to_string() }
        }
        let classes = labels.len();
        let frames = probabilities.len() / classes.max(1);
        let fps = if fps > 0.0 { fps } else { f64::NAN };
        let n = segments.len();
        let repeat = |v: &str, n: usize| -> ArrayRef {
            let mut b = StringBuilder::with_capacity(n, n * v.len());
            for _ in 0..n {
                b.append_value(v);
            }
            Arc::new(b.finish())
        };
        let seg_batch = named_batch(
            self.segments.schema(),
            vec![
                ("sequence_id", repeat(sequence_id, n)),
                ("segment_index", Arc::new(Int32Array::from_iter_values(0..n as i32))),
                ("primitive", Arc::new(StringArray::from_iter_values(segments.iter().map(|s| labels[s.class].as_str())))),
                ("start_frame", Arc::new(Int32Array::from_iter_values(segments.iter().map(|s| s.start as i32)))),
                ("end_frame", Arc::new(Int32Array::from_iter_values(segments.iter().map(|s| s.end as i32)))),
                ("start_time", Arc::new(Float64Array::from_iter_values(segments.iter().map(|s| s.start as f64 / fps)))),
                ("end_time", Arc::new(Float64Array::from_iter_values(segments.iter().map(|s| s.end as f64 / fps)))),
                ("confidence", Arc::new(Float32Array::from_iter_values(segments.iter().map(|s| s.confidence)))),
                ("min_confidence", Arc::new(Float32Array::from_iter_values(segments.iter().map(|s| s.min_confidence)))),
                ("content_hash", repeat(content_hash, n)),
                ("model_id", repeat(&self.model_id, n)),
                ("source", repeat(&self.model_id, n)),
                ("run_id", repeat(&self.run_id, n)),
            ],
        )
        .map_err(arrow(SEGMENTS_TABLE))?;
        self.segments.write(&seg_batch)?;

        let best = super::argmax_per_frame(probabilities, classes);
        let offsets = arrow_buffer::OffsetBuffer::from_lengths(std::iter::repeat_n(classes, frames));
        let values = Float32Array::from(probabilities[..frames * classes].to_vec());
        let list = ListArray::try_new(Arc::new(list_item(DataType::Float32)), offsets, Arc::new(values), None).map_err(arrow(FRAME_PREDICTIONS))?;
        let pred_batch = named_batch(
            self.predictions.schema(),
            vec![
                ("sequence_id", repeat(sequence_id, frames)),
                ("frame", Arc::new(Int32Array::from_iter_values(0..frames as i32))),
                ("primitive", Arc::new(StringArray::from_iter_values(best.iter().map(|&c| labels[c].as_str())))),
                ("confidence", Arc::new(Float32Array::from_iter_values(best.iter().enumerate().map(|(f, &c)| probabilities[f * classes + c])))),
                ("probabilities", Arc::new(list)),
                ("model_id", repeat(&self.model_id, frames)),
                ("run_id", repeat(&self.run_id, frames)),
            ],
        )
        .map_err(arrow(FRAME_PREDICTIONS))?;
        self.predictions.write(&pred_batch)?;
        Ok(())
    }

    /// Finishes the part files and publishes both tables atomically.
    pub fn publish(self) -> Result<(), SegmentError> {
        self.segments.finish()?;
        self.predictions.finish()?;
        self.snapshot.publish()?;
        Ok(())
    }
}

/// Checks a model id is safe in file names (16 lowercase hex digits are; be strict anyway).
pub fn valid_model_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

#[cfg(test)]
mod tests {
    #[test]
    fn model_ids_are_file_name_safe() {
        assert!(super::valid_model_id("0123abcd0123abcd"));
        assert!(!super::valid_model_id("../x"));
        assert!(!super::valid_model_id(""));
    }

    #[test]
    fn schema_files_load() {
        for t in super::TABLES {
            let s = crate::lake::TableSchema::load(t).unwrap();
            assert!(s.columns.iter().any(|c| c.name == "model_id"));
        }
    }
}
